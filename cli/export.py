"""``seasnake export``: a checkpoint's policy as an ONNX or TorchScript file.

The file maps observations to the policy's probabilities and its greedy action (what ``seasnake
eval`` runs); see :mod:`seasnake.common.export` for the inputs and outputs. Arguments are checked
before torch is imported, so a wrong path is reported at once.
"""

from __future__ import annotations

from pathlib import Path

import typer

EXIT_BAD_INPUT = 2
FORMATS = ("onnx", "torchscript")
SUFFIX = {"onnx": ".onnx", "torchscript": ".torchscript.pt"}


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


def export_command(
    checkpoint: Path = typer.Argument(
        ..., help="a learner checkpoint (learner-*.pt) or a folder of them (its newest)"
    ),
    fmt: str = typer.Option("onnx", "--format", "-f", help="onnx or torchscript"),
    out: Path | None = typer.Option(
        None,
        "--out",
        "-o",
        help="file to write (default: the checkpoint's name, .onnx or .torchscript.pt, here)",
    ),
) -> None:
    """Export a trained policy (probabilities and greedy action) to ONNX or TorchScript."""
    if fmt not in FORMATS:
        _fail(f"--format {fmt!r}: choose onnx or torchscript")
    if not checkpoint.exists():
        _fail(f"{checkpoint}: no such checkpoint file or folder")
    if checkpoint.is_dir():
        found = sorted(checkpoint.glob("learner-*.pt"))
        if not found:
            _fail(f"{checkpoint}: no learner-*.pt checkpoint in this folder")
        checkpoint = found[-1]  # zero-padded versions: the last name is the newest
    if out is None:
        out = Path(checkpoint.name.removesuffix(".pt") + SUFFIX[fmt])
    if out.is_dir() or not out.parent.is_dir():
        _fail(f"--out {out}: expected a file path in an existing folder")

    if fmt == "onnx":
        import importlib.util

        if importlib.util.find_spec("onnx") is None:
            _fail("--format onnx needs the onnx package: pip install 'seasnake[export]' "
                  "(or use --format torchscript)")  # fmt: skip

    from seasnake.common.checkpoints import CheckpointError, load_policy
    from seasnake.common.export import export_policy

    try:
        policy = load_policy(checkpoint)
    except CheckpointError as error:
        _fail(str(error))
    outputs = export_policy(policy, out, fmt)  # type: ignore[arg-type]
    typer.echo(
        f"wrote {out} ({fmt}): input obs float32 (batch, {policy.spec.obs_dim}); "
        f"outputs {', '.join(outputs)} (action = greedy, as seasnake eval)"
    )


def register(app: typer.Typer) -> None:
    """Add ``export`` to the top-level command."""
    app.command("export")(export_command)

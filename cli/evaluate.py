"""``seasnake eval``: the paper's evaluation (cycles per metre over seeded simulated arrays).

Every controller named (``--policy`` and each ``--compare``: ``compliant``, ``open-loop`` or a
checkpoint) runs the same arrays from identical starts. The first is compared with each other
one array by array (``common/comparison.py``: mean and median, Wilcoxon signed-rank p, a
bootstrap 95 % interval of the ratio of means). A learned policy acts greedily (``--sample``:
sampled; ``--sampled-too``: both rows). ``--json`` prints ``{"controllers": {NAME: {"trials":
[...], "mean", "median", "variance"}}, "comparisons": {NAME: {...}}}``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import typer

EXIT_BAD_INPUT = 2


def _resolve(name: str) -> tuple[str, str]:
    """(what to evaluate, its row label) of one controller name, checked before any heavy
    import: a checkpoint folder becomes its newest file, labelled by its learner version."""
    if name in ("compliant", "open-loop"):
        return name, name
    path = Path(name)
    if path.is_dir():
        found = sorted(path.glob("learner-*.pt"))  # zero-padded versions: last is newest
        if not found:
            raise ValueError(f"{path}: no such checkpoint (no learner-*.pt in this folder)")
        path = found[-1]
    if not path.is_file():
        raise ValueError(f"{path}: no such checkpoint (or use 'compliant' or 'open-loop')")
    match = _VERSION.match(path.name)
    return str(path), f"learned v{int(match.group(1))}" if match else path.name


_VERSION = re.compile(r"^learner-(\d+)\.pt$")


def eval_command(
    policy: str = typer.Option(
        "compliant",
        "--policy",
        help="'compliant', 'open-loop', a learner checkpoint, or a folder of them (its newest)",
    ),
    compare: list[str] = typer.Option(
        [], "--compare", help="another controller to run on the same arrays (repeatable)"
    ),
    trials: int = typer.Option(15, "--trials", "-n", min=1, help="number of arrays"),
    seed: int = typer.Option(0, "--seed", help="evaluation seed (the arrays and starts)"),
    seconds: float = typer.Option(15.0, "--seconds", min=4.0, help="length of each trial, s"),
    sample: bool = typer.Option(False, "--sample", help="sample actions instead of greedy"),
    sampled_too: bool = typer.Option(
        False, "--sampled-too", help="score each learned policy greedy and sampled"
    ),
    plot: Path | None = typer.Option(None, "--plot", help="write the Figure-4 bar chart PNG"),
    as_json: bool = typer.Option(False, "--json", help="machine-readable output"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress on stderr"),
) -> None:
    """Score controllers in simulation: per trial cycles/m (lower is better), mean, variance.
    Learned policies act greedily unless --sample; progress goes to stderr (a bar in a terminal,
    one line per trial otherwise)."""
    if plot is not None and not plot.parent.is_dir():  # before minutes of simulation
        typer.echo(f"error: --plot {plot}: no folder {plot.parent}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    names = [policy, *(c for c in compare if c != policy)]
    resolved = []
    for name in names:
        try:
            resolved.append(_resolve(name))
        except ValueError as error:
            typer.echo(f"error: {error}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
    labels = [label for _, label in resolved]
    labels = [
        label if labels.count(label) == 1 else f"{label} ({target})"
        for (target, _), label in zip(resolved, labels, strict=True)
    ]

    from seasnake.common.comparison import describe, paired, summary
    from seasnake.common.evaluation import COMPLIANT, OPEN_LOOP, evaluate, plot_results
    from seasnake.common.progress import Progress, format_number

    runs: list[tuple[str, str, bool]] = []  # (controller, row label, greedy)
    for (target, _), label in zip(resolved, labels, strict=True):
        if sampled_too and target not in (COMPLIANT, OPEN_LOOP):
            runs += [(target, f"{label} (greedy)", True), (target, f"{label} (sampled)", False)]
        else:
            runs.append((target, label, not sample))
    results = []
    for target, label, greedy in runs:
        with Progress(f"eval {label}", trials, "trial", enabled=not quiet) as progress:
            try:
                result = evaluate(
                    target, trials=trials, seed=seed, greedy=greedy, seconds=seconds,
                    on_trial=lambda _i, score: progress.advance(
                        f"{format_number(score, 'cycles/m')}"
                    ),
                )  # fmt: skip
            except (OSError, ValueError, KeyError) as error:
                typer.echo(f"error: {target}: {error}", err=True)
                raise typer.Exit(EXIT_BAD_INPUT) from None
        result.name = label
        results.append(result)
    controllers = {r.name: {**r.to_json(), **summary(r.trials)} for r in results}
    first = results[0]
    comparisons = {other.name: paired(first.trials, other.trials) for other in results[1:]}
    if plot is not None:
        try:
            plot_results(results, plot)
        except OSError as error:
            typer.echo(f"error: --plot {plot}: cannot write ({error.strerror or error})", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
    if as_json:
        document = {"controllers": controllers, "comparisons": comparisons, "seed": seed}
        typer.echo(json.dumps(document, allow_nan=False))
        return
    for result in results:
        row = " ".join(f"{v:.2f}" for v in result.trials)
        stats = controllers[result.name]
        typer.echo(f"{result.name}: {row}")
        typer.echo(
            f"  mean {result.mean:.3f}  median {stats['median']:.3f}  variance "
            f"{result.variance:.3f} cycles/m (lower is better)"
        )
    for name, comparison in comparisons.items():
        typer.echo(describe(first.name, comparison, name))


def register(app: typer.Typer) -> None:
    """Add ``eval`` to the top-level command."""
    app.command("eval")(eval_command)

"""``seasnake eval``: the paper's evaluation (cycles per metre over seeded simulated arrays).

Every controller named (``--policy`` and each ``--compare``) runs the same arrays from identical
starts. ``--json`` prints ``{"controllers": {NAME: {"trials": [...], "mean", "variance"}}}``.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

EXIT_BAD_INPUT = 2


def eval_command(
    policy: str = typer.Option(
        "compliant", "--policy", help="'compliant' or a checkpoint file of a learned policy"
    ),
    compare: list[str] = typer.Option(
        [], "--compare", help="another controller to run on the same arrays (repeatable)"
    ),
    trials: int = typer.Option(15, "--trials", "-n", min=1, help="number of arrays"),
    seed: int = typer.Option(0, "--seed", help="evaluation seed (the arrays and starts)"),
    seconds: float = typer.Option(15.0, "--seconds", min=4.0, help="length of each trial, s"),
    sample: bool = typer.Option(False, "--sample", help="sample actions instead of greedy"),
    plot: Path | None = typer.Option(None, "--plot", help="write the Figure-4 bar chart PNG"),
    as_json: bool = typer.Option(False, "--json", help="machine-readable output"),
) -> None:
    """Score controllers in simulation: per trial cycles/m (lower is better), mean, variance."""
    from seasnake.common.evaluation import evaluate, plot_results

    if plot is not None and not plot.parent.is_dir():  # before minutes of simulation
        typer.echo(f"error: --plot {plot}: no folder {plot.parent}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    names = [policy, *(c for c in compare if c != policy)]
    results = []
    for name in names:
        try:
            results.append(
                evaluate(name, trials=trials, seed=seed, greedy=not sample, seconds=seconds)
            )
        except (OSError, ValueError, KeyError) as error:
            typer.echo(f"error: {name}: {error}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
    controllers = {}
    for name, result in zip(names, results, strict=True):
        result.name = name if name == "compliant" else Path(name).name
        controllers[result.name] = result.to_json()
    if plot is not None:
        try:
            plot_results(results, plot)
        except OSError as error:
            typer.echo(f"error: --plot {plot}: cannot write ({error.strerror or error})", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
    if as_json:
        typer.echo(json.dumps({"controllers": controllers, "seed": seed}, allow_nan=False))
        return
    for result in results:
        row = " ".join(f"{v:.2f}" for v in result.trials)
        typer.echo(f"{result.name}: {row}")
        typer.echo(f"  mean {result.mean:.3f}  variance {result.variance:.3f} cycles/m")


def register(app: typer.Typer) -> None:
    """Add ``eval`` to the top-level command."""
    app.command("eval")(eval_command)

"""``seasnake experiment ablations``: data and loss ablations on a finished paper run (stages in
``seasnake.services.experiments.ablations``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def ablations(
    run: Annotated[
        Path, typer.Option("--run", help="a finished `seasnake experiment paper` output folder")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="output folder (resumable)")],
    variant: Annotated[
        list[str] | None,
        typer.Option(
            "--variant", help="both, hardware-only, sim-only, both-paper-loss (default: all)"
        ),
    ] = None,
    episodes: Annotated[
        int, typer.Option("--episodes", min=1, help="episodes per worker, every variant")
    ] = 10_000,
    budget: Annotated[
        float, typer.Option("--budget", min=1.0, help="wall-clock cap per variant (s)")
    ] = 3600.0,
) -> None:
    """Train each variant as the paper's training stage does (same episodes per worker) and
    score it on the run's evaluation set A against its compliant controller."""
    from seasnake.services.experiments.ablations import run_ablations

    document = run_ablations(
        run, out, variants=variant, episodes_per_worker=episodes, budget_s=budget,
        echo=typer.echo,
    )  # fmt: skip
    from seasnake.common.comparison import fewer_or_more

    compliant = document["compliant"]["mean"]
    for name, entry in document["variants"].items():
        typer.echo(
            f"{name}: {entry['learned']['mean']:.2f} vs compliant {compliant:.2f} "
            f"({fewer_or_more(entry['verdict']['gain'])} cycles/m; stopped by "
            f"{entry['stop_reason']})"
        )
    typer.echo(f"results: {out / 'ablations.json'}, {out / 'ablations.png'}")


def register(app: typer.Typer) -> None:
    """Add ``seasnake experiment ablations`` to ``app``."""
    app.command("ablations")(ablations)

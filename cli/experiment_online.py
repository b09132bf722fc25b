"""``seasnake experiment online``: online learning from a finished paper run's offline policy
(stages in ``seasnake.services.experiments.online``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def online(
    run: Annotated[
        Path, typer.Option("--run", help="a finished `seasnake experiment paper` output folder")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="output folder (resumable)")],
    budget: Annotated[
        float, typer.Option("--budget", min=1.0, help="online training wall-clock (s)")
    ] = 1800.0,
    workers: Annotated[
        int | None,
        typer.Option("--workers", min=1, help="evaluation processes (default: the run's)"),
    ] = None,
    checkpoint_every: Annotated[
        int, typer.Option("--checkpoint-every", min=1, help="learner updates between checkpoints")
    ] = 500,
    recorder_seconds: Annotated[
        float | None,
        typer.Option(
            "--recorder-seconds", min=0.1, help="length of each recorded trial (default: the run's)"
        ),
    ] = None,
) -> None:
    """Start the learner from the run's offline policy and train online in simulation (body +
    6 window workers, the recorder growing the trial database) for BUDGET seconds; score the
    online policy on the run's evaluation set A against the offline policy and the compliant
    controller. Numbers in OUT/online.json, the figure in OUT/online.png."""
    from seasnake.services.experiments.online import run_online

    document = run_online(
        run, out, budget_s=budget, workers=workers, checkpoint_every=checkpoint_every,
        recorder_seconds=recorder_seconds, echo=typer.echo,
    )  # fmt: skip
    from seasnake.common.comparison import describe, fewer_or_more

    v = document["verdict"]
    training, database = document["training"], document["database"]
    typer.echo(
        f"started from the offline policy: {document['started_from_offline']} "
        f"(v{document['start']['version']}); {training['online_updates']} online updates in "
        f"{training['train_s']:.0f} s; {database['trials_added']} trials recorded"
    )
    typer.echo(
        f"set A: online {document['online']['mean']:.2f}, offline {document['offline']['mean']:.2f}"
        f", compliant {document['compliant']['mean']:.2f} cycles/m; vs offline "
        f"{fewer_or_more(v['vs_offline']['gain'])} cycles/m"
    )
    if v["vs_compliant"] is not None:
        typer.echo("  " + describe("online", v["vs_compliant"], "compliant"))
    typer.echo(f"results: {out / 'online.json'}, {out / 'online.png'}")


def register(app: typer.Typer) -> None:
    """Add ``seasnake experiment online`` to ``app``."""
    app.command("online")(online)

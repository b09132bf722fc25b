"""``seasnake experiment online``: online learning from a finished paper run's offline policy
(stages in ``seasnake.services.experiments.online``)."""

from __future__ import annotations

import typer

from seasnake.common.settings import Flag, settings_command
from seasnake.services.experiments.settings import OnlineSettings


@settings_command(
    OnlineSettings,
    "run", Flag("out", "--out", "-o"), Flag("budget_s", "--budget"), "workers",
    "checkpoint_every", "recorder_seconds",
)  # fmt: skip
def online(settings: OnlineSettings) -> None:
    """Start the learner from the run's offline policy and train online in simulation (body +
    6 window workers, the recorder growing the trial database) for BUDGET seconds; score the
    online policy on the run's evaluation set A against the offline policy and the compliant
    controller. Numbers in OUT/online.json, the figure in OUT/online.png."""
    from seasnake.services.experiments.online import run_online

    out = settings.out
    document = run_online(
        settings.run, out, echo=typer.echo, **settings.model_dump(exclude={"run", "out"})
    )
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

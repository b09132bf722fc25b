"""``seasnake experiment online``: online learning from a finished paper run's offline policy
(stages in ``seasnake.services.experiments.online``)."""

from __future__ import annotations

import typer

from seasnake.common.settings import Flag, settings_command
from seasnake.services.experiments.settings import OnlineSettings


@settings_command(
    OnlineSettings,
    "run", Flag("out", "--out", "-o"), Flag("budget_s", "--budget"), "workers",
    "checkpoint_every", "recorder_seconds", "algorithm", "start", "iterations", "seed",
)  # fmt: skip
def online(settings: OnlineSettings) -> None:
    """Start from the run's offline policy and train online in simulation. a3c (default): the
    learner with body + 6 window workers, the recorder growing the trial database, for BUDGET
    seconds; scored on set A against the offline policy and the compliant controller
    (OUT/online.json, OUT/online.png). ppo: PPO for the six windows in one process for
    ITERATIONS; its validation-selected policy scored on sets A and B, greedy and sampled,
    against the offline policy, compliant and the open loop (OUT/online-ppo.json,
    OUT/online-ppo.png, OUT/tensorboard)."""
    if settings.algorithm == "ppo":
        _online_ppo(settings)
        return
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


def _online_ppo(settings: OnlineSettings) -> None:
    from seasnake.common.comparison import describe
    from seasnake.services.experiments.online_ppo import run_online_ppo
    from seasnake.services.learner.ppo_windows import PPOSettings

    ppo = PPOSettings(iterations=settings.iterations, seed=settings.seed, select_by="sampled")
    document = run_online_ppo(
        settings.run, settings.out, ppo, start=settings.start, workers=settings.workers,
        echo=typer.echo,
    )  # fmt: skip
    training = document["training"]
    typer.echo(
        f"PPO from {document['start']}: {training['episodes']} episodes; selected iteration "
        f"{training['best_iteration']} (sampled validation {training['best_validation']:.2f} "
        "cycles/m)"
    )
    for name, entry in document["sets"].items():
        for mode in ("greedy", "sampled"):
            for baseline in ("compliant", "open_loop", "offline"):
                comparison = entry.get(f"{mode}_vs_{baseline}")
                if comparison is not None:
                    label = baseline.replace("_", " ")
                    typer.echo(f"  {name}: " + describe(f"PPO {mode}", comparison, label))
    typer.echo(f"results: {settings.out / 'online-ppo.json'}, {settings.out / 'online-ppo.png'}")


def register(app: typer.Typer) -> None:
    """Add ``seasnake experiment online`` to ``app``."""
    app.command("online")(online)

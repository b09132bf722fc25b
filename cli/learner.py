"""`seasnake learner`: run the A3C learner (the same as ``python -m seasnake.services.learner``).

Flags override ``SEASNAKE_LEARNER_*`` environment variables, which override the defaults of
:class:`seasnake.services.learner.settings.LearnerSettings`; the bus comes from
``SEASNAKE_ZENOH_*`` /
``SEASNAKE_NAMESPACE`` or ``--connect`` / ``--namespace``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated, Any

import typer

HELP = (
    "Run the learner: apply actors' gradients with Adam, publish weights, answer status, "
    "checkpoint (resuming from the newest checkpoint in --checkpoint-dir)."
)


def _widths(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    parts = [p for p in text.replace("x", ",").split(",") if p.strip()]
    if len(parts) != 2 or not all(p.strip().isdigit() and int(p) > 0 for p in parts):
        raise typer.BadParameter(f"expected two positive widths like 64,64; got {text!r}")
    return int(parts[0]), int(parts[1])


def learner(
    checkpoint_dir: Annotated[
        Path | None, typer.Option(help="Write checkpoints here and resume from the newest.")
    ] = None,
    env: Annotated[
        str | None, typer.Option(help="Gymnasium id whose spaces define the model.")
    ] = None,
    lr: Annotated[float | None, typer.Option(help="Adam learning rate (paper: 1e-4).")] = None,
    max_grad_norm: Annotated[
        float | None, typer.Option(help="Clip gradients to this L2 norm (0 = off).")
    ] = None,
    max_staleness: Annotated[
        int | None, typer.Option(help="Reject gradients lagging more versions than this.")
    ] = None,
    publish_every: Annotated[
        int | None, typer.Option(help="Publish weights every k updates.")
    ] = None,
    coalesce_publish: Annotated[
        bool | None,
        typer.Option(
            "--coalesce-publish/--no-coalesce-publish",
            help="While gradients are queued, publish only once the queue drains (or 32 "
            "updates pass).",
        ),
    ] = None,
    checkpoint_every_updates: Annotated[
        int | None, typer.Option(help="Checkpoint every N updates (0 = off).")
    ] = None,
    checkpoint_every_s: Annotated[
        float | None, typer.Option(help="Checkpoint every T seconds (0 = off).")
    ] = None,
    keep_checkpoints: Annotated[
        int | None, typer.Option(help="How many checkpoints to keep.")
    ] = None,
    tensorboard_dir: Annotated[
        Path | None, typer.Option(help="Write TensorBoard scalars here.")
    ] = None,
    queue_size: Annotated[int | None, typer.Option(help="Bound of the incoming queue.")] = None,
    actor_hidden: Annotated[
        str | None, typer.Option(help="Actor hidden widths, e.g. 64,64.")
    ] = None,
    critic_hidden: Annotated[int | None, typer.Option(help="Critic hidden width.")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed of the initial weights.")] = None,
    connect: Annotated[
        str | None, typer.Option(help="Zenoh endpoints to connect to (comma-separated).")
    ] = None,
    namespace: Annotated[str | None, typer.Option(help="Training namespace.")] = None,
    connect_timeout: Annotated[
        float | None, typer.Option(help="Seconds to keep retrying the router at start.")
    ] = None,
    log_level: Annotated[str, typer.Option(help="Logging level.")] = "INFO",
) -> None:
    """Run the learner until SIGTERM / Ctrl-C (a final checkpoint is written)."""
    from pydantic import ValidationError

    from seasnake.common.bus_settings import BusSettings
    from seasnake.services.learner.service import RouterUnreachableError, run_learner
    from seasnake.services.learner.settings import LearnerSettings

    logging.basicConfig(
        level=log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    given: dict[str, Any] = {
        "checkpoint_dir": checkpoint_dir,
        "env": env,
        "lr": lr,
        "max_grad_norm": max_grad_norm,
        "max_staleness": max_staleness,
        "publish_every": publish_every,
        "coalesce_publish": coalesce_publish,
        "checkpoint_every_updates": checkpoint_every_updates,
        "checkpoint_every_s": checkpoint_every_s,
        "keep_checkpoints": keep_checkpoints,
        "tensorboard_dir": tensorboard_dir,
        "queue_size": queue_size,
        "actor_hidden": _widths(actor_hidden),
        "critic_hidden": critic_hidden,
        "seed": seed,
        "connect_timeout_s": connect_timeout,
    }
    bus_given = {"zenoh_connect": connect, "namespace": namespace}
    try:
        settings = LearnerSettings(**{k: v for k, v in given.items() if v is not None})
        bus = BusSettings(**{k: v for k, v in bus_given.items() if v is not None})
    except ValidationError as exc:
        typer.echo(f"error: invalid learner settings:\n{exc}", err=True)
        raise typer.Exit(2) from None
    try:
        run_learner(settings, bus)
    except RouterUnreachableError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(3) from None
    except ValueError as exc:  # a model mismatch with the checkpoints, an unknown --env
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command(name="learner", help=HELP)(learner)


def standalone() -> None:
    """``python -m seasnake.services.learner``: the same command on its own."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command(help=HELP)(learner)
    app(prog_name="python -m seasnake.services.learner")

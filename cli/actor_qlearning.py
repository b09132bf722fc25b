"""``seasnake actor qlearning``: online Q-learning trials on the cube snake, on board.

Registered into ``seasnake actor`` by :func:`register`; the experiment
(``seasnake experiment qlearning``) starts two of these, each hosting half the trials. Its
options are the fields of
:class:`~seasnake.services.actors.qlearning.settings.QLearningActorSettings`
(:func:`~seasnake.common.settings.settings_command`), as every actor's are.
"""

from __future__ import annotations

import json
from typing import Annotated

import typer

from seasnake.common.settings import Flag, settings_command
from seasnake.services.actors.qlearning.settings import QLearningActorSettings


def register(actor_app: typer.Typer) -> None:
    """Add the ``qlearning`` command to ``seasnake actor``."""
    actor_app.command("qlearning")(qlearning_command)


@settings_command(
    QLearningActorSettings,
    "trial", "out", "iterations", "joints", "learning_rate", "threshold",
    Flag("stream", "--stream/--no-stream"), "checkpoint_every", "actor_id",
)  # fmt: skip
def qlearning_command(
    settings: QLearningActorSettings,
    connect: Annotated[
        str | None,
        typer.Option("--connect", help="router endpoint(s) (env SEASNAKE_ZENOH_CONNECT)"),
    ] = None,
    namespace: Annotated[
        str | None, typer.Option("--namespace", help="namespace (env SEASNAKE_NAMESPACE)")
    ] = None,
) -> None:
    """Online Q-learning (tabular / iFDD) or random trials, transitions streamed to replay."""
    from seasnake.cli.actor import actor_bus
    from seasnake.services.actors.qlearning_actor import TrialSpec, run_qlearning_actor
    from seasnake.services.actors.runtime import actor_runtime, setup_logging

    setup_logging()
    s = settings
    try:
        specs = [TrialSpec.parse(t, s.iterations, s.joints) for t in s.trial]
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    with actor_runtime("qlearning", actor_bus(connect, namespace), s.actor_id) as ctx:
        counters = run_qlearning_actor(
            ctx, specs, s.out, s.qlearning(), s.stream, s.checkpoint_every
        )
    typer.echo(json.dumps(counters))

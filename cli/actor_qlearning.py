"""``seasnake actor qlearning``: online Q-learning trials on the cube snake, on board.

Registered into ``seasnake actor`` by :func:`register`; the experiment
(``seasnake experiment qlearning``) starts two of these, each hosting half the trials.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def register(actor_app: typer.Typer) -> None:
    """Add the ``qlearning`` command to ``seasnake actor``."""
    actor_app.command("qlearning")(qlearning_command)


def qlearning_command(
    trial: Annotated[
        list[str],
        typer.Option(
            "--trial",
            help="POLICY:SEED[:ITERATIONS[:JOINTS]], POLICY = random | tabular | ifdd; repeatable",
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="folder for the trials' records")],
    iterations: Annotated[int, typer.Option(help="default iterations per trial", min=1)] = 25_000,
    joints: Annotated[int, typer.Option(help="default joints (2 or 3)", min=2, max=3)] = 3,
    learning_rate: Annotated[float, typer.Option(help="step size", min=1e-6, max=1.0)] = 0.5,
    threshold: Annotated[float, typer.Option(help="iFDD relevance threshold, m", min=1e-9)] = 1.0,
    stream: Annotated[bool, typer.Option(help="stream transitions to replay")] = True,
    checkpoint_every: Annotated[int, typer.Option(help="rounds between record writes", min=1)] = (
        25_000
    ),
    connect: Annotated[
        str | None,
        typer.Option("--connect", help="router endpoint(s) (env SEASNAKE_ZENOH_CONNECT)"),
    ] = None,
    namespace: Annotated[
        str | None, typer.Option("--namespace", help="namespace (env SEASNAKE_NAMESPACE)")
    ] = None,
    actor_id: Annotated[str | None, typer.Option("--actor-id", envvar="SEASNAKE_ACTOR_ID")] = None,
) -> None:
    """Online Q-learning (tabular / iFDD) or random trials, transitions streamed to replay."""
    from seasnake.cli.actor import _bus
    from seasnake.services.actors.qlearning.settings import QLearningSettings
    from seasnake.services.actors.qlearning_actor import TrialSpec, run_qlearning_actor
    from seasnake.services.actors.runtime import actor_runtime, setup_logging

    setup_logging()
    try:
        specs = [TrialSpec.parse(t, iterations, joints) for t in trial]
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    settings = QLearningSettings(learning_rate=learning_rate, discovery_threshold=threshold)
    with actor_runtime("qlearning", _bus(connect, namespace), actor_id) as ctx:
        counters = run_qlearning_actor(ctx, specs, out, settings, stream, checkpoint_every)
    typer.echo(json.dumps(counters))

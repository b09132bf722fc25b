"""`seasnake learner`: run the learner (the same as ``python -m seasnake.services.learner``).

Every flag is a field of :class:`seasnake.services.learner.settings.LearnerSettings` (its default
and help come from there, written once); flags override ``SEASNAKE_LEARNER_*`` environment
variables, which override the defaults. The bus comes from ``SEASNAKE_ZENOH_*`` /
``SEASNAKE_NAMESPACE`` or ``--connect`` / ``--namespace``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer

from seasnake.common.settings import option
from seasnake.services.learner.settings import LearnerSettings

HELP = (
    "Run the learner: update the weights (default kind a3c: apply actors' gradients with "
    "Adam), publish them, answer status, checkpoint (resuming from the newest checkpoint in "
    "--checkpoint-dir)."
)


def _widths(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    parts = [p for p in text.replace("x", ",").split(",") if p.strip()]
    if len(parts) != 2 or not all(p.strip().isdigit() and int(p) > 0 for p in parts):
        raise typer.BadParameter(f"expected two positive widths like 64,64; got {text!r}")
    return int(parts[0]), int(parts[1])


def _json_object(text: str | None, flag: str) -> dict | None:
    if text is None:
        return None
    import json

    try:
        value = json.loads(text)
    except ValueError as exc:
        raise typer.BadParameter(f"{flag} is not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise typer.BadParameter(f'{flag} must be a JSON object like {{"algorithm": "td3"}}')
    return value


S = LearnerSettings  # every option's default and help come from this class's fields


def learner(
    kind: Annotated[str | None, option(S, "kind")] = None,
    checkpoint_dir: Annotated[Path | None, option(S, "checkpoint_dir")] = None,
    env: Annotated[str | None, option(S, "env")] = None,
    lr: Annotated[float | None, option(S, "lr")] = None,
    adam_eps: Annotated[float | None, option(S, "adam_eps")] = None,
    max_grad_norm: Annotated[float | None, option(S, "max_grad_norm")] = None,
    max_staleness: Annotated[int | None, option(S, "max_staleness")] = None,
    max_own_lag: Annotated[int | None, option(S, "max_own_lag")] = None,
    publish_every: Annotated[int | None, option(S, "publish_every")] = None,
    coalesce_publish: Annotated[
        bool | None,
        option(S, "coalesce_publish", "--coalesce-publish/--no-coalesce-publish"),
    ] = None,
    checkpoint_every_updates: Annotated[int | None, option(S, "checkpoint_every_updates")] = None,
    checkpoint_every_s: Annotated[float | None, option(S, "checkpoint_every_s")] = None,
    keep_checkpoints: Annotated[int | None, option(S, "keep_checkpoints")] = None,
    tensorboard_dir: Annotated[Path | None, option(S, "tensorboard_dir")] = None,
    tensorboard_every_s: Annotated[float | None, option(S, "tensorboard_every_s")] = None,
    queue_size: Annotated[int | None, option(S, "queue_size")] = None,
    queue_max_bytes: Annotated[int | None, option(S, "queue_max_bytes")] = None,
    max_frame_bytes: Annotated[int | None, option(S, "max_frame_bytes")] = None,
    actor_queue: Annotated[int | None, option(S, "actor_queue")] = None,
    fair_share: Annotated[float | None, option(S, "fair_share")] = None,
    share_window_s: Annotated[float | None, option(S, "share_window_s")] = None,
    share_slack: Annotated[int | None, option(S, "share_slack")] = None,
    actor_rate: Annotated[float | None, option(S, "actor_rate")] = None,
    actor_burst: Annotated[int | None, option(S, "actor_burst")] = None,
    max_env_steps_per_gradient: Annotated[
        int | None, option(S, "max_env_steps_per_gradient")
    ] = None,
    max_metric_abs: Annotated[float | None, option(S, "max_metric_abs")] = None,
    robust: Annotated[bool | None, option(S, "robust", "--robust/--no-robust")] = None,
    robust_norm_factor: Annotated[float | None, option(S, "robust_norm_factor")] = None,
    robust_min_cosine: Annotated[float | None, option(S, "robust_min_cosine")] = None,
    actor_hidden: Annotated[str | None, option(S, "actor_hidden")] = None,
    critic_hidden: Annotated[int | None, option(S, "critic_hidden")] = None,
    seed: Annotated[int | None, option(S, "seed")] = None,
    ddpg: Annotated[str | None, option(S, "ddpg")] = None,
    replay_batches: Annotated[int | None, option(S, "replay_batches")] = None,
    connect_timeout: Annotated[
        float | None, option(S, "connect_timeout_s", "--connect-timeout")
    ] = None,
    metrics_port: Annotated[int | None, option(S, "metrics_port")] = None,
    metrics_host: Annotated[str | None, option(S, "metrics_host")] = None,
    connect: Annotated[
        str | None, typer.Option(help="Zenoh endpoints to connect to (comma-separated).")
    ] = None,
    namespace: Annotated[str | None, typer.Option(help="Training namespace.")] = None,
    log_level: Annotated[str, typer.Option(help="Logging level.")] = "INFO",
) -> None:
    """Run the learner until SIGTERM / Ctrl-C (a final checkpoint is written)."""
    from pydantic import ValidationError

    from seasnake.common.bus_settings import BusSettings
    from seasnake.services.learner.service import RouterUnreachableError, run_learner

    logging.basicConfig(
        level=log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    given = {name: value for name, value in locals().items() if name in FLAG_FIELDS}
    given = {FLAG_FIELDS[name]: value for name, value in given.items()}
    given["actor_hidden"] = _widths(actor_hidden)
    given["ddpg"] = _json_object(ddpg, "--ddpg")
    bus_given = {"zenoh_connect": connect, "namespace": namespace}
    try:
        settings = LearnerSettings.from_flags(**given)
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


#: parameter of :func:`learner` -> the ``LearnerSettings`` field it sets
FLAG_FIELDS: dict[str, str] = {
    name: name for name in LearnerSettings.model_fields if name != "connect_timeout_s"
} | {"connect_timeout": "connect_timeout_s"}


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command(name="learner", help=HELP)(learner)


def standalone() -> None:
    """``python -m seasnake.services.learner``: the same command on its own."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command(help=HELP)(learner)
    app(prog_name="python -m seasnake.services.learner")

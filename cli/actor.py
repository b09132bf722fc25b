"""``seasnake actor KIND``: start one actor (also ``python -m seasnake.services.actors KIND``).

Each kind's settings are one class of :mod:`seasnake.services.actors.settings` (environment
``SEASNAKE_*``, as ``deploy/compose.yaml`` configures them); every option here is derived from a
field of it (default and help written once, there). Flags beat environment variables, which beat
the defaults. ``--connect tcp/HOST:PORT`` joins a running session from another shell. At start
each actor writes its effective settings into the run directory (``SEASNAKE_RUN_DIR``, set by
``seasnake up``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from pydantic import BaseModel

from seasnake.cli import actor_qlearning
from seasnake.common.settings import Flag, ProcessSettings, options_of, settings_command
from seasnake.services.actors.settings import (
    BodySettings,
    EnvActorSettings,
    OfflineActorSettings,
    RecorderSettings,
    WindowActorSettings,
)

S = TypeVar("S", bound=ProcessSettings)

actor_app = typer.Typer(
    help="Start an actor: env copy, body + window workers, offline worker, recorder.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
actor_qlearning.register(actor_app)

Connect = Annotated[
    str | None,
    typer.Option(
        "--connect", help="router endpoint(s), comma-separated (env SEASNAKE_ZENOH_CONNECT)"
    ),
]
Namespace = Annotated[
    str | None, typer.Option("--namespace", help="training namespace (env SEASNAKE_NAMESPACE)")
]
Credentials = Annotated[
    str | None,
    typer.Option(
        "--credentials",
        help="credentials folder (env SEASNAKE_CREDENTIALS), e.g. RUN_DIR/credentials/guest-1 of "
        "a `seasnake up` session; the actor id is then the certificate's name",
    ),
]


def actor_bus(connect: str | None, namespace: str | None, credentials: str | None = None) -> Any:
    """Flags, then ``SEASNAKE_*``, then the latest ``seasnake up`` session
    (``common/session_file.py``): with no flags an actor joins that session with one of its
    spare identities (``RUN_DIR/guests``)."""
    import os

    from seasnake.common.session_file import client_bus, read_latest_session
    from seasnake.services.actors.identity_pool import CLAIMS_ENV

    try:
        bus = client_bus(
            "actor", connect=connect or None, namespace=namespace or None,
            credentials=credentials or None, note=lambda line: typer.echo(line, err=True),
        )  # fmt: skip
    except ValueError as exc:
        raise typer.BadParameter(str(exc).splitlines()[0]) from None
    record = read_latest_session()
    if record is not None and record.actors is not None and bus.credentials == record.actors:
        os.environ.setdefault(CLAIMS_ENV, str(record.actor_claims))  # this session's claims
    return bus


def _refuse_dict_observation(env_id: str, env_kwargs: dict[str, Any]) -> None:
    """An exploring actor (DDPG/TD3) takes a flat Box observation: a usage error otherwise,
    before joining the bus (``common/flat_observation.py``)."""
    from seasnake.common.envs import make_env
    from seasnake.common.flat_observation import flat_observation_dim

    try:
        env = make_env(env_id, env_kwargs)
    except Exception as exc:  # an unknown id or bad kwargs: the actor would fail the same way
        raise typer.BadParameter(f"--env {env_id} with --env-kwargs {env_kwargs}: {exc}") from None
    try:
        flat_observation_dim(env.observation_space, "--explore (DDPG/TD3 from replay)")
    except ValueError as exc:
        raise typer.BadParameter(f"--env-kwargs {json.dumps(env_kwargs)}: {exc}") from None
    finally:
        env.close()


def _json_kwargs(text: str, flag: str = "--env-kwargs") -> dict[str, Any]:
    try:
        value = json.loads(text) if text else {}
    except ValueError as exc:
        raise typer.BadParameter(f"{flag} is not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise typer.BadParameter(f"{flag} must be a JSON object")
    return value


def _record(ctx: Any, *models: Any) -> Path | None:
    """Write the actor's effective settings into the run directory (if there is one)."""
    from seasnake.common.settings import run_directory, write_effective_settings

    return write_effective_settings(
        run_directory(), ctx.actor_id, *models, extra={"kind": ctx.kind}
    )


def _report(counters: dict[str, Any]) -> None:
    typer.echo(json.dumps(counters, default=str))


def _json_flag(flag: str) -> Any:
    """A parser of a JSON-object flag's text (``--env-kwargs '{"render_mode": null}'``)."""
    return lambda text: text if isinstance(text, dict) else _json_kwargs(text, flag)


ENV_KWARGS = Flag("env_kwargs", "--env-kwargs", parse=_json_flag("--env-kwargs"))


def actor_command(
    kind: str,
    settings: type[S],
    *fields: str | Flag,
    check: Callable[[S], None] | None = None,
) -> Callable[[Callable[[Any, S], dict[str, Any]]], Callable[..., None]]:
    """``seasnake actor KIND``: options from ``settings``' ``fields`` and the bus's; ``check``
    (a usage error, before joining the bus), then ``run(ctx, settings)`` inside the actor's
    runtime, its settings recorded and its counters printed. ``run`` only calls the actor."""

    def decorate(run: Callable[[Any, S], dict[str, Any]]) -> Callable[..., None]:
        def command(
            settings: Any,
            connect: Connect = None,
            namespace: Namespace = None,
            credentials: Credentials = None,
        ) -> None:
            from seasnake.services.actors.runtime import actor_runtime, setup_logging

            setup_logging()
            if check is not None:
                check(settings)
            bus = actor_bus(connect, namespace, credentials)
            with actor_runtime(kind, bus, settings.actor_id) as ctx:
                _record(ctx, settings, bus)
                _report(run(ctx, settings))

        command.__name__, command.__doc__ = f"{kind}_command", run.__doc__
        wrapped = settings_command(settings, *fields)(command)
        actor_app.command(kind)(wrapped)
        return wrapped

    return decorate


def _check_env(s: EnvActorSettings) -> None:
    if s.explore:
        _exploration(s.exploration)
        _refuse_dict_observation(s.env_id, s.env_kwargs)


@actor_command(
    "env", EnvActorSettings,
    Flag("env_id", "--env"), ENV_KWARGS, "seed", "n_steps", "gamma", "entropy_coef", "max_steps",
    Flag("explore", "--explore/--no-explore"),
    Flag("exploration", parse=_json_flag("--exploration")), "actor_id",
    check=_check_env,
)  # fmt: skip
def env_command(ctx: Any, s: EnvActorSettings) -> dict[str, Any]:
    """One environment copy (any registered gymnasium id) as an A3C worker."""
    from seasnake.common.settings import run_directory
    from seasnake.services.actors.env_actor import run_env_actor

    return run_env_actor(
        ctx, s.env_id, env_kwargs=s.env_kwargs, seed=s.seed, settings=s.a3c(),
        learner_settings=s.learner_client, clients=s.replay_client, max_steps=s.max_steps,
        exploration=_exploration(s.exploration) if s.explore else None,
        episode_dir=run_directory() if s.explore else None,
    )  # fmt: skip


@actor_command(
    "body", BodySettings,
    "body_id", ENV_KWARGS, "seed", Flag("deadline_s", "--deadline"), "max_steps", "actor_id",
)  # fmt: skip
def body_command(ctx: Any, s: BodySettings) -> dict[str, Any]:
    """One simulated snake whose 6 windows are `window` actors."""
    from seasnake.services.actors.body import run_body

    return run_body(
        ctx, s.body_id, env_kwargs=s.env_kwargs, seed=s.seed, deadline_s=s.deadline_s,
        clients=s.replay_client, max_steps=s.max_steps,
    )  # fmt: skip


@actor_command(
    "window", WindowActorSettings,
    "window", Flag("replica", hidden=True), "body_id", "n_steps", "gamma", "entropy_coef",
    "actor_id",
)  # fmt: skip
def window_command(ctx: Any, s: WindowActorSettings) -> dict[str, Any]:
    """The A3C worker of one window of a `body`."""
    from seasnake.services.actors.window_worker import run_window

    return run_window(
        ctx, s.body_id, s.window_index(), settings=s.a3c(), learner_settings=s.learner_client
    )


@actor_command(
    "offline", OfflineActorSettings,
    "window", "episodes", "length", Flag("trial_source", "--source"), "seed", "gamma",
    "entropy_coef", "actor_id",
)  # fmt: skip
def offline_command(ctx: Any, s: OfflineActorSettings) -> dict[str, Any]:
    """The paper's training: A3C gradients on trial episodes sampled from replay."""
    from seasnake.services.actors.offline import run_offline

    return run_offline(
        ctx, s.window, episodes_per_gradient=s.episodes, length=s.length,
        source=s.trial_source, seed=s.seed, settings=s.a3c(), clients=s.replay_client,
        learner_settings=s.learner_client, reward=s.reward, labels=s.labels,
    )  # fmt: skip


@actor_command("recorder", RecorderSettings, "seconds", "seed", "max_trials", "actor_id")
def recorder_command(ctx: Any, s: RecorderSettings) -> dict[str, Any]:
    """Compliant-controller trials in the simulator, uploaded to replay as they finish."""
    from seasnake.services.actors.recorder import run_recorder

    return run_recorder(ctx, seconds=s.seconds, seed=s.seed, max_trials=s.max_trials)


#: command -> (its function, its settings class, {parameter: field} where the names differ)
COMMANDS: dict[str, tuple[Any, type[BaseModel], dict[str, str]]] = {
    name: (
        command,
        options_of(command).settings,
        {f.parameter: f.field for f in options_of(command).flags.values()},
    )
    for name, command in {
        "env": env_command,
        "body": body_command,
        "window": window_command,
        "offline": offline_command,
        "recorder": recorder_command,
    }.items()
}


def register(app: typer.Typer) -> None:
    """Add ``seasnake actor ...`` to ``app``."""
    app.add_typer(actor_app, name="actor")


def _exploration(fields: dict[str, Any]) -> Any:
    """``exploration`` (flag or ``SEASNAKE_EXPLORATION``) as :class:`ExplorationSettings`."""
    from pydantic import ValidationError

    from seasnake.common.exploration import ExplorationSettings

    try:
        return ExplorationSettings(**fields)
    except (TypeError, ValidationError) as exc:
        raise typer.BadParameter(f"--exploration: {exc}") from None

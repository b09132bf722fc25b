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
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from pydantic import ValidationError

from seasnake.cli import actor_qlearning
from seasnake.common.settings import ProcessSettings, option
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


def _bus(connect: str | None, namespace: str | None, credentials: str | None = None) -> Any:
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


def _settings(cls: type[S], **flags: Any) -> S:
    """``cls`` from the environment with the given flags (by field name) on top; a bad value is
    a usage error naming its flag."""
    if isinstance(flags.get("env_kwargs"), str):
        flags["env_kwargs"] = _json_kwargs(flags["env_kwargs"])
    try:
        return cls.from_flags(**flags)
    except ValidationError as exc:
        flag_of = {field: param for param, field in FLAG_RENAMES.items()}
        problems = []
        for error in exc.errors():
            field = str(error["loc"][0]) if error["loc"] else "?"
            flag = "--" + flag_of.get(field, field).replace("_", "-")
            problems.append(f"{flag} (env {cls.env_var(field)}): {error['msg']}")
        raise typer.BadParameter("; ".join(problems)) from None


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


#: parameters named differently from their fields (``--deadline`` sets ``deadline_s``)
FLAG_RENAMES = {"deadline": "deadline_s", "source": "trial_source", "env": "env_id"}

Env, Win, Off, Body, Rec = (
    EnvActorSettings,
    WindowActorSettings,
    OfflineActorSettings,
    BodySettings,
    RecorderSettings,
)


@actor_app.command("env")
def env_command(
    env_id: Annotated[str | None, option(Env, "env_id", "--env")] = None,
    env_kwargs: Annotated[str | None, option(Env, "env_kwargs", "--env-kwargs")] = None,
    seed: Annotated[int | None, option(Env, "seed")] = None,
    n_steps: Annotated[int | None, option(Env, "n_steps")] = None,
    gamma: Annotated[float | None, option(Env, "gamma")] = None,
    entropy_coef: Annotated[float | None, option(Env, "entropy_coef")] = None,
    max_steps: Annotated[int | None, option(Env, "max_steps")] = None,
    explore: Annotated[bool | None, option(Env, "explore", "--explore/--no-explore")] = None,
    exploration: Annotated[str | None, option(Env, "exploration")] = None,
    connect: Connect = None,
    namespace: Namespace = None,
    actor_id: Annotated[str | None, option(Env, "actor_id")] = None,
    credentials: Credentials = None,
) -> None:
    """One environment copy (any registered gymnasium id) as an A3C worker."""
    from seasnake.common.settings import run_directory
    from seasnake.services.actors.env_actor import run_env_actor
    from seasnake.services.actors.runtime import actor_runtime, setup_logging

    setup_logging()
    s = _settings(
        Env, env_id=env_id, env_kwargs=env_kwargs, seed=seed, n_steps=n_steps, gamma=gamma,
        entropy_coef=entropy_coef, max_steps=max_steps, actor_id=actor_id, explore=explore,
        exploration=None if exploration is None else _json_kwargs(exploration, "--exploration"),
    )  # fmt: skip
    noise = _exploration(s.exploration) if s.explore else None
    if s.explore:
        _refuse_dict_observation(s.env_id, s.env_kwargs)
    bus = _bus(connect, namespace, credentials)
    with actor_runtime("env", bus, s.actor_id) as ctx:
        _record(ctx, s, bus)
        _report(
            run_env_actor(
                ctx, s.env_id, env_kwargs=s.env_kwargs, seed=s.seed, settings=s.a3c(),
                learner_settings=s.learner_client, clients=s.replay_client,
                max_steps=s.max_steps, exploration=noise,
                episode_dir=run_directory() if s.explore else None,
            )
        )  # fmt: skip


@actor_app.command("body")
def body_command(
    body_id: Annotated[str | None, option(Body, "body_id")] = None,
    env_kwargs: Annotated[str | None, option(Body, "env_kwargs", "--env-kwargs")] = None,
    seed: Annotated[int | None, option(Body, "seed")] = None,
    deadline: Annotated[float | None, option(Body, "deadline_s", "--deadline")] = None,
    max_steps: Annotated[int | None, option(Body, "max_steps")] = None,
    connect: Connect = None,
    namespace: Namespace = None,
    actor_id: Annotated[str | None, option(Body, "actor_id")] = None,
    credentials: Credentials = None,
) -> None:
    """One simulated snake whose 6 windows are `window` actors."""
    from seasnake.services.actors.body import run_body
    from seasnake.services.actors.runtime import actor_runtime, setup_logging

    setup_logging()
    s = _settings(
        Body, body_id=body_id, env_kwargs=env_kwargs, seed=seed, deadline_s=deadline,
        max_steps=max_steps, actor_id=actor_id,
    )  # fmt: skip
    bus = _bus(connect, namespace, credentials)
    with actor_runtime("body", bus, s.actor_id) as ctx:
        _record(ctx, s, bus)
        _report(
            run_body(
                ctx, s.body_id, env_kwargs=s.env_kwargs, seed=s.seed, deadline_s=s.deadline_s,
                clients=s.replay_client, max_steps=s.max_steps,
            )
        )  # fmt: skip


@actor_app.command("window")
def window_command(
    window: Annotated[int | None, option(Win, "window")] = None,
    replica: Annotated[int | None, option(Win, "replica", hidden=True)] = None,
    body_id: Annotated[str | None, option(Win, "body_id")] = None,
    n_steps: Annotated[int | None, option(Win, "n_steps")] = None,
    gamma: Annotated[float | None, option(Win, "gamma")] = None,
    entropy_coef: Annotated[float | None, option(Win, "entropy_coef")] = None,
    connect: Connect = None,
    namespace: Namespace = None,
    actor_id: Annotated[str | None, option(Win, "actor_id")] = None,
    credentials: Credentials = None,
) -> None:
    """The A3C worker of one window of a `body`."""
    from seasnake.services.actors.runtime import actor_runtime, setup_logging
    from seasnake.services.actors.window_worker import run_window

    setup_logging()
    s = _settings(
        Win, window=window, replica=replica, body_id=body_id, n_steps=n_steps, gamma=gamma,
        entropy_coef=entropy_coef, actor_id=actor_id,
    )  # fmt: skip
    bus = _bus(connect, namespace, credentials)
    with actor_runtime("window", bus, s.actor_id) as ctx:
        _record(ctx, s, bus)
        _report(
            run_window(
                ctx, s.body_id, s.window_index(), settings=s.a3c(),
                learner_settings=s.learner_client,
            )
        )  # fmt: skip


@actor_app.command("offline")
def offline_command(
    window: Annotated[int | None, option(Off, "window")] = None,
    episodes: Annotated[int | None, option(Off, "episodes")] = None,
    length: Annotated[int | None, option(Off, "length")] = None,
    source: Annotated[str | None, option(Off, "trial_source", "--source")] = None,
    seed: Annotated[int | None, option(Off, "seed")] = None,
    gamma: Annotated[float | None, option(Off, "gamma")] = None,
    entropy_coef: Annotated[float | None, option(Off, "entropy_coef")] = None,
    connect: Connect = None,
    namespace: Namespace = None,
    actor_id: Annotated[str | None, option(Off, "actor_id")] = None,
    credentials: Credentials = None,
) -> None:
    """The paper's training: A3C gradients on trial episodes sampled from replay."""
    from seasnake.services.actors.offline import run_offline
    from seasnake.services.actors.runtime import actor_runtime, setup_logging

    setup_logging()
    s = _settings(
        Off, window=window, episodes=episodes, length=length, trial_source=source, seed=seed,
        gamma=gamma, entropy_coef=entropy_coef, actor_id=actor_id,
    )  # fmt: skip
    bus = _bus(connect, namespace, credentials)
    with actor_runtime("offline", bus, s.actor_id) as ctx:
        _record(ctx, s, bus)
        _report(
            run_offline(
                ctx, s.window, episodes_per_gradient=s.episodes, length=s.length,
                source=s.trial_source, seed=s.seed, settings=s.a3c(), clients=s.replay_client,
                learner_settings=s.learner_client, reward=s.reward, labels=s.labels,
            )
        )  # fmt: skip


@actor_app.command("recorder")
def recorder_command(
    seconds: Annotated[float | None, option(Rec, "seconds")] = None,
    seed: Annotated[int | None, option(Rec, "seed")] = None,
    max_trials: Annotated[int | None, option(Rec, "max_trials")] = None,
    connect: Connect = None,
    namespace: Namespace = None,
    actor_id: Annotated[str | None, option(Rec, "actor_id")] = None,
    credentials: Credentials = None,
) -> None:
    """Compliant-controller trials in the simulator, uploaded to replay as they finish."""
    from seasnake.services.actors.recorder import run_recorder
    from seasnake.services.actors.runtime import actor_runtime, setup_logging

    setup_logging()
    s = _settings(Rec, seconds=seconds, seed=seed, max_trials=max_trials, actor_id=actor_id)
    bus = _bus(connect, namespace, credentials)
    with actor_runtime("recorder", bus, s.actor_id) as ctx:
        _record(ctx, s, bus)
        _report(run_recorder(ctx, seconds=s.seconds, seed=s.seed, max_trials=s.max_trials))


#: command -> (its function, its settings class, {parameter: field} where the names differ)
COMMANDS: dict[str, tuple[Any, type[ProcessSettings], dict[str, str]]] = {
    "env": (env_command, Env, {}),
    "body": (body_command, Body, {"deadline": "deadline_s"}),
    "window": (window_command, Win, {}),
    "offline": (offline_command, Off, {"source": "trial_source"}),
    "recorder": (recorder_command, Rec, {}),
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

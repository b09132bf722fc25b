"""``seasnake actor KIND``: start one A3C actor (also ``python -m seasnake.services.actors KIND``).

Every option can also come from a ``SEASNAKE_*`` environment variable (as ``deploy/compose.yaml``
configures them); ``--connect tcp/HOST:PORT`` joins a running session from another shell.
"""

from __future__ import annotations

import json
from typing import Annotated, Any

import typer

actor_app = typer.Typer(
    help="Start an A3C actor: env copy, body + window workers, offline worker, recorder.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

Connect = Annotated[
    str | None,
    typer.Option(
        "--connect", help="router endpoint(s), comma-separated (env SEASNAKE_ZENOH_CONNECT)"
    ),
]
Namespace = Annotated[
    str | None, typer.Option("--namespace", help="training namespace (env SEASNAKE_NAMESPACE)")
]
ActorId = Annotated[
    str | None,
    typer.Option("--actor-id", envvar="SEASNAKE_ACTOR_ID", help="default: KIND-HOST-PID"),
]
NSteps = Annotated[
    int, typer.Option("--n-steps", envvar="SEASNAKE_N_STEPS", help="rollout length", min=1)
]
Gamma = Annotated[float, typer.Option("--gamma", envvar="SEASNAKE_GAMMA", help="discount")]
Entropy = Annotated[float, typer.Option("--entropy-coef", envvar="SEASNAKE_ENTROPY_COEF")]
BodyId = Annotated[str, typer.Option("--body-id", envvar="SEASNAKE_BODY_ID")]
Seed = Annotated[int | None, typer.Option("--seed", envvar="SEASNAKE_SEED")]
EnvKwargs = Annotated[
    str, typer.Option("--env-kwargs", envvar="SEASNAKE_ENV_KWARGS", help="JSON make kwargs")
]


def _bus(connect: str | None, namespace: str | None) -> Any:
    from seasnake.common.bus_settings import BusSettings

    overrides: dict[str, Any] = {}
    if connect:
        overrides["zenoh_connect"] = connect
    if namespace:
        overrides["namespace"] = namespace
    try:
        return BusSettings(**overrides)
    except ValueError as exc:
        raise typer.BadParameter(str(exc).splitlines()[0]) from None


def _settings(n_steps: int, gamma: float, entropy_coef: float) -> Any:
    from seasnake.services.actors.settings import A3CSettings

    try:
        return A3CSettings(n_steps=n_steps, gamma=gamma, entropy_coef=entropy_coef)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None


def _json_kwargs(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text) if text else {}
    except ValueError as exc:
        raise typer.BadParameter(f"--env-kwargs is not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise typer.BadParameter("--env-kwargs must be a JSON object")
    return value


def _report(counters: dict[str, Any]) -> None:
    typer.echo(json.dumps(counters, default=str))


@actor_app.command("env")
def env_command(
    env_id: Annotated[
        str, typer.Option("--env", envvar="SEASNAKE_ENV_ID", help="gymnasium id")
    ] = "seasnake/SnakeWindows-v0",
    env_kwargs: EnvKwargs = "",
    seed: Seed = None,
    n_steps: NSteps = 89,
    gamma: Gamma = 0.995,
    entropy_coef: Entropy = 0.01,
    max_steps: Annotated[int | None, typer.Option(help="stop after this many env steps")] = None,
    explore: Annotated[
        bool,
        typer.Option(
            "--explore/--no-explore",
            envvar="SEASNAKE_ACTOR_EXPLORE",
            help="act for the replay learner (--kind ddpg): deterministic policy + noise, "
            "stream transitions, no gradients",
        ),
    ] = False,
    exploration: Annotated[
        str,
        typer.Option(
            envvar="SEASNAKE_ACTOR_EXPLORATION",
            help='--explore: ExplorationSettings as JSON, e.g. {"noise": "ou", "sigma": 0.2}',
        ),
    ] = "",
    connect: Connect = None,
    namespace: Namespace = None,
    actor_id: ActorId = None,
) -> None:
    """One environment copy (any registered gymnasium id) as an A3C worker, or (--explore) an
    exploring actor for the replay learner."""
    from seasnake.services.actors.env_actor import run_env_actor
    from seasnake.services.actors.runtime import actor_runtime, setup_logging

    setup_logging()
    kwargs = _json_kwargs(env_kwargs)
    settings = _settings(n_steps, gamma, entropy_coef)
    explore_settings = _exploration(exploration) if explore else None
    with actor_runtime("env", _bus(connect, namespace), actor_id) as ctx:
        _report(
            run_env_actor(
                ctx,
                env_id,
                env_kwargs=kwargs,
                seed=seed,
                settings=settings,
                max_steps=max_steps,
                exploration=explore_settings,
            )
        )


def _exploration(text: str) -> Any:
    from pydantic import ValidationError

    from seasnake.common.exploration import ExplorationSettings

    try:
        return ExplorationSettings(**_json_kwargs(text))
    except ValidationError as exc:
        raise typer.BadParameter(f"--exploration: {exc}") from None


@actor_app.command("body")
def body_command(
    body_id: BodyId = "body-0",
    env_kwargs: EnvKwargs = "",
    seed: Seed = None,
    deadline: Annotated[
        float,
        typer.Option(
            "--deadline", envvar="SEASNAKE_DEADLINE_S", help="seconds per step", min=0.001
        ),
    ] = 0.05,
    max_steps: Annotated[int | None, typer.Option(help="stop after this many steps")] = None,
    connect: Connect = None,
    namespace: Namespace = None,
    actor_id: ActorId = None,
) -> None:
    """One simulated snake whose 6 windows are `window` actors."""
    from seasnake.services.actors.body import run_body
    from seasnake.services.actors.runtime import actor_runtime, setup_logging

    setup_logging()
    kwargs = _json_kwargs(env_kwargs)
    with actor_runtime("body", _bus(connect, namespace), actor_id) as ctx:
        _report(
            run_body(
                ctx, body_id, env_kwargs=kwargs, seed=seed, deadline_s=deadline, max_steps=max_steps
            )
        )


@actor_app.command("window")
def window_command(
    window: Annotated[
        int | None,
        typer.Option(
            "--window",
            envvar="SEASNAKE_WINDOW",
            help="window index 0..5 (default: from the replica number, SEASNAKE_REPLICA)",
        ),
    ] = None,
    replica: Annotated[int, typer.Option(envvar="SEASNAKE_REPLICA", hidden=True)] = 0,
    body_id: BodyId = "body-0",
    n_steps: NSteps = 89,
    gamma: Gamma = 0.995,
    entropy_coef: Entropy = 0.01,
    connect: Connect = None,
    namespace: Namespace = None,
    actor_id: ActorId = None,
) -> None:
    """The A3C worker of one window of a `body`."""
    from seasnake.services.actors.runtime import actor_runtime, setup_logging
    from seasnake.services.actors.window_worker import run_window

    setup_logging()
    window = replica if window is None else window
    if not 0 <= window < 64:
        raise typer.BadParameter(f"window {window} is outside 0..63")
    settings = _settings(n_steps, gamma, entropy_coef)
    with actor_runtime("window", _bus(connect, namespace), actor_id) as ctx:
        _report(run_window(ctx, body_id, window, settings=settings))


@actor_app.command("offline")
def offline_command(
    window: Annotated[
        int | None, typer.Option("--window", envvar="SEASNAKE_WINDOW", help="default: all")
    ] = None,
    episodes: Annotated[int, typer.Option(help="episodes per gradient", min=1)] = 1,
    length: Annotated[int, typer.Option(help="episode length", min=1)] = 89,
    source: Annotated[
        str | None, typer.Option(envvar="SEASNAKE_TRIAL_SOURCE", help="hardware | sim")
    ] = None,
    seed: Seed = None,
    gamma: Gamma = 0.995,
    entropy_coef: Entropy = 0.01,
    connect: Connect = None,
    namespace: Namespace = None,
    actor_id: ActorId = None,
) -> None:
    """The paper's training: A3C gradients on trial episodes sampled from replay."""
    from seasnake.services.actors.offline import run_offline
    from seasnake.services.actors.runtime import actor_runtime, setup_logging

    setup_logging()
    if source not in (None, "hardware", "sim"):
        raise typer.BadParameter(f"--source must be hardware or sim, got {source!r}")
    settings = _settings(length, gamma, entropy_coef)
    with actor_runtime("offline", _bus(connect, namespace), actor_id) as ctx:
        _report(
            run_offline(
                ctx,
                window,
                episodes_per_gradient=episodes,
                length=length,
                source=source,
                seed=seed,
                settings=settings,  # type: ignore[arg-type]
            )
        )


@actor_app.command("recorder")
def recorder_command(
    seconds: Annotated[float, typer.Option(help="length of each trial", min=0.1)] = 15.0,
    seed: Annotated[int, typer.Option(envvar="SEASNAKE_SEED")] = 0,
    max_trials: Annotated[int | None, typer.Option(help="stop after this many")] = None,
    connect: Connect = None,
    namespace: Namespace = None,
    actor_id: ActorId = None,
) -> None:
    """Compliant-controller trials in the simulator, uploaded to replay as they finish."""
    from seasnake.services.actors.recorder import run_recorder
    from seasnake.services.actors.runtime import actor_runtime, setup_logging

    setup_logging()
    with actor_runtime("recorder", _bus(connect, namespace), actor_id) as ctx:
        _report(run_recorder(ctx, seconds=seconds, seed=seed, max_trials=max_trials))


def register(app: typer.Typer) -> None:
    """Add ``seasnake actor ...`` to ``app``."""
    app.add_typer(actor_app, name="actor")

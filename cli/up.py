"""``seasnake up``: run a local training session from ``deploy/compose.yaml``.

The compose services become real local processes (same commands, environment and replicas) around
an embedded Zenoh router; a preset (``deploy/presets/NAME.yaml``) picks and tunes them. With no
flags it runs the ``default`` preset: a short session that learns visibly and stops by itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from pydantic import ValidationError

from seasnake.cli.errors import describe_validation
from seasnake.common.bus_settings import RouterSettings
from seasnake.common.settings import env_var, option
from seasnake.deploy import COMPOSE_FILE
from seasnake.services.launcher.presets import PresetError, available_presets, load_preset

PRESET_HELP = (
    f"a preset of deploy/presets/ ({', '.join(available_presets(COMPOSE_FILE))}), full (the "
    "compose file unchanged), or a preset YAML file; default: the snake's offline window "
    "policy on the shipped trials, then scored against compliant"
)


def _parse_scale(values: list[str]) -> dict[str, int]:
    scale = {}
    for value in values:
        name, sep, count = value.partition("=")
        if not sep or not name or not count.isdigit():
            raise typer.BadParameter(f"--scale takes SERVICE=N, got {value!r}")
        scale[name] = int(count)
    return scale


def up(
    file: Annotated[
        Path, typer.Option("-f", "--file", help="compose file (default: the installed one)")
    ] = COMPOSE_FILE,
    preset: Annotated[
        str,
        typer.Option("--preset", "-p", help=PRESET_HELP),
    ] = "default",
    scale: Annotated[
        list[str] | None, typer.Option("--scale", help="SERVICE=N replicas (repeatable)")
    ] = None,
    duration: Annotated[
        float | None, typer.Option(help="stop after this many seconds (default: the preset's)")
    ] = None,
    listen: Annotated[
        str | None,
        typer.Option(
            help="endpoint of the embedded router (default tls/127.0.0.1:7447; with --insecure "
            "tcp/127.0.0.1:7447)"
        ),
    ] = None,
    namespace: Annotated[
        str | None, typer.Option(help="training namespace (env SEASNAKE_NAMESPACE)")
    ] = None,
    run_dir: Annotated[
        Path | None, typer.Option(help="logs, checkpoints, replay data (default runs/<time>)")
    ] = None,
    print_plan: Annotated[
        bool, typer.Option("--print-plan", help="print the processes as JSON and exit")
    ] = False,
    insecure: Annotated[
        bool,
        typer.Option(
            "--insecure",
            help="open tcp bus, no credentials (loopback experiments only; default: TLS + "
            "access control with throwaway credentials in RUN_DIR/credentials)",
        ),
    ] = False,
    guests: Annotated[
        int,
        typer.Option(
            help="spare actor identities (RUN_DIR/credentials/guest-N) for actors joining "
            "from other shells",
            min=0,
            max=100,
        ),
    ] = 2,
    tensorboard: Annotated[
        bool,
        typer.Option(
            "--tensorboard/--no-tensorboard",
            help="the learner's TensorBoard scalars in RUN_DIR/tensorboard/learner (view: "
            "tensorboard --logdir RUN_DIR/tensorboard)",
        ),
    ] = True,
    max_gradient_rate: Annotated[
        float | None, option(RouterSettings, "max_gradient_rate", "--max-gradient-rate")
    ] = None,
) -> None:
    """Run a local training session: embedded router + the compose file's services."""
    import logging

    if not file.is_file():
        raise typer.BadParameter(
            f"no compose file at {file}; run from the repository root or pass -f FILE"
        )
    try:  # before the session's imports (torch, pybullet): a wrong name is reported at once
        load_preset(preset, file)
    except PresetError as exc:
        typer.echo(f"seasnake up: {exc}", err=True)
        raise typer.Exit(2) from None

    from seasnake.services.launcher.session import (
        DEFAULT_LISTEN,
        SessionError,
        SessionOptions,
        run_session,
    )

    logging.basicConfig(level=logging.WARNING, format="%(name)s %(levelname)s %(message)s")
    if max_gradient_rate is None:  # the router child reads SEASNAKE_ROUTER_*: check them here
        try:
            max_gradient_rate = RouterSettings().max_gradient_rate
        except ValidationError as exc:
            error = exc.errors()[0]
            where = env_var(RouterSettings, str(error["loc"][0])) if error["loc"] else "?"
            raise typer.BadParameter(f"{where} {error.get('input')!r}: {error['msg']}") from None
    if listen is None:
        listen = DEFAULT_LISTEN
    elif not insecure and listen.startswith("tcp/"):
        typer.echo(
            f"seasnake up: --listen {listen}: a secure session (the default) speaks TLS only, so "
            f"it listens on tls/{listen.removeprefix('tcp/')} (add --insecure for an open tcp bus)",
            err=True,
        )
    try:
        options = SessionOptions(
            compose_file=file, preset=preset, scale=_parse_scale(scale or []), duration=duration,
            listen=listen, namespace=namespace, run_dir=run_dir, print_plan=print_plan,
            insecure=insecure, guests=guests, tensorboard=tensorboard,
            max_gradient_rate=max_gradient_rate,
        )  # fmt: skip
        code = run_session(options, echo=typer.echo)
    except SessionError as exc:
        typer.echo(f"seasnake up: {exc}", err=True)
        raise typer.Exit(2) from None
    except ValidationError as exc:  # names the option: "--duration -1: ..."
        raise typer.BadParameter(describe_validation(exc)) from None
    except ValueError as exc:
        raise typer.BadParameter(str(exc).splitlines()[0]) from None
    raise typer.Exit(code)


def register(app: typer.Typer) -> None:
    """Add ``seasnake up`` to ``app``."""
    app.command("up")(up)

"""``seasnake up``: one local training session from the compose file.

The launcher runs the Zenoh router as a supervised child (standing in for the router container;
restarted if it dies: ``router_process.py``), starts the planned processes in dependency order
(waiting on a dependency's status key when compose asks for ``service_healthy``), prints a
live status line, and ends after ``--duration`` or on Ctrl-C / SIGTERM: every process stopped
in stop order (the learner checkpoints on SIGTERM), then a short evaluation of the final
checkpoint.

Secure by default: throwaway credentials under ``<run-dir>/credentials`` (one identity per
process, ``services/launcher/credentials.py``), the router on TLS with the access control of
``common/access_policy.py``; ``--insecure`` keeps the open ``tcp`` bus for loopback experiments.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from pydantic import BaseModel, Field

from seasnake.common.bus import open_session, query_json, tls_endpoints
from seasnake.common.bus_settings import BusSettings
from seasnake.common.credentials import CredentialsError
from seasnake.common.keys import Keys
from seasnake.common.private_files import make_private
from seasnake.deploy import COMPOSE_FILE
from seasnake.services.launcher.compose import ComposeError, load_services
from seasnake.services.launcher.credentials import (
    CREDENTIALS_DIR,
    READER,
    guest_names,
    role_of,
    session_credentials,
    with_credentials,
    without_credentials,
)
from seasnake.services.launcher.monitor import SessionMonitor, status_line
from seasnake.services.launcher.plan import ProcessSpec, build_plan
from seasnake.services.launcher.presets import Preset, PresetError, load_preset
from seasnake.services.launcher.router_process import RouterStartError, SupervisedRouter
from seasnake.services.launcher.summary import checkpoint_dir_of, summarize
from seasnake.services.launcher.supervisor import Supervisor

log = logging.getLogger("seasnake.launcher")
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
INTERRUPTED_EXIT = 130  # 128 + SIGINT, what a shell reports for a Ctrl-C


class SessionOptions(BaseModel):
    compose_file: Path = COMPOSE_FILE
    preset: str = "default"
    scale: dict[str, int] = Field(default_factory=dict)
    duration: float | None = Field(default=None, gt=0)
    listen: str = DEFAULT_LISTEN
    namespace: str | None = None
    run_dir: Path | None = None
    print_plan: bool = False
    status_every_s: float = Field(default=2.0, gt=0)
    health_timeout_s: float = Field(default=120.0, gt=0)
    stop_timeout_s: float = Field(default=30.0, gt=0)
    insecure: bool = False
    guests: int = Field(default=2, ge=0, le=100)


class SessionError(RuntimeError):
    """A session that cannot start (the message says why and what to try)."""


def prepare(options: SessionOptions) -> tuple[list[ProcessSpec], Preset, Path, str]:
    """The plan, the preset, the run directory and the namespace of a session."""
    try:
        services = load_services(options.compose_file)
        preset = load_preset(options.preset, options.compose_file)
        namespace = options.namespace or os.environ.get("SEASNAKE_NAMESPACE") or "default"
        run_dir = options.run_dir or Path("runs") / time.strftime("%Y%m%d-%H%M%S")
        plan = build_plan(
            services, preset, router_endpoint=options.listen, run_dir=run_dir.resolve(),
            namespace=namespace, scale=options.scale,
        )  # fmt: skip
        if options.insecure:
            plan = without_credentials(plan)
        else:
            root = (run_dir / CREDENTIALS_DIR).resolve()
            plan = with_credentials(plan, root, router_endpoint(options))
    except (ComposeError, PresetError, CredentialsError) as exc:
        raise SessionError(str(exc)) from None
    return plan, preset, run_dir, namespace


def router_endpoint(options: SessionOptions) -> str:
    """Where the session's processes connect: ``--listen``, as ``tls/`` unless ``--insecure``."""
    return options.listen if options.insecure else tls_endpoints([options.listen])[0]


def _make_credentials(options: SessionOptions, plan: list[ProcessSpec], run_dir: Path) -> Path:
    """The session's throwaway authority and identities; returns the credentials root."""
    root = (run_dir / CREDENTIALS_DIR).resolve()
    services = load_services(options.compose_file)
    roles = {name: role_of(service) for name, service in services.items()}
    try:
        session_credentials(plan, root, roles, guests=options.guests)
    except (CredentialsError, OSError) as exc:
        raise SessionError(f"cannot write the session's credentials in {root}: {exc}") from None
    return root


def run_session(options: SessionOptions, echo: Callable[[str], None] = print) -> int:
    """Run a session to its end; the exit code: 0 when it ended as asked and every process
    stopped cleanly, 1 when a process failed (its code is printed, its log kept)."""
    plan, preset, run_dir, namespace = prepare(options)
    if options.print_plan:
        echo(json.dumps([spec.model_dump() for spec in plan], indent=2))
        return 0
    duration = options.duration or preset.duration
    stop = threading.Event()
    reason = ["duration"]

    def on_signal(signum: int, _frame: object) -> None:
        reason[0] = signal.Signals(signum).name
        stop.set()

    make_private(run_dir)  # 0700/0600 for everything the session writes (docs/security.md)
    credentials = None if options.insecure else _make_credentials(options, plan, run_dir)
    # the router is a supervised child, restarted if it dies (services/launcher/router_process)
    router = SupervisedRouter(
        options.listen,
        None if credentials is None else credentials / "router",
        run_dir / "logs" / "router.log",
        echo,
    )
    try:
        router.start()
    except RouterStartError as exc:  # the endpoint is taken, or not a valid endpoint
        raise SessionError(
            f"cannot listen on {options.listen} ({exc}); is another session running? "
            "Try --listen tcp/127.0.0.1:PORT with a free port."
        ) from None
    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    supervisor = Supervisor(run_dir / "logs", cwd=Path.cwd())
    endpoint = router_endpoint(options)
    reader = None if credentials is None else credentials / READER
    bus = BusSettings(zenoh_connect=[endpoint], namespace=namespace, credentials=reader)
    session = open_session(bus)
    keys = Keys(namespace)
    monitor = SessionMonitor(session, keys)
    echo(
        f"seasnake up: preset {preset.name!r}, {len(plan)} processes, router {endpoint}"
        f", namespace {namespace}, logs in {run_dir / 'logs'}"
    )
    if credentials is None:
        echo("seasnake up: --insecure: the bus is open to anyone who can reach it")
    else:
        guests = guest_names(options.guests)
        echo(
            f"seasnake up: credentials in {credentials} (TLS + access control); "
            f"`seasnake status --connect {endpoint} --credentials {credentials / READER}`"
            + (f"; join an actor with --credentials {credentials / guests[0]}" if guests else "")
        )
    end = None if duration is None else time.monotonic() + duration
    try:
        healthy: set[str] = set()
        for spec in plan:
            if stop.is_set():
                break
            for dep, condition in spec.depends_on.items():
                if condition == "service_healthy" and dep not in healthy:
                    _wait_healthy(session, keys, plan, dep, supervisor, stop, options)
                    healthy.add(dep)
            try:
                supervisor.start(spec)
            except OSError as exc:  # the program is missing or not executable
                raise SessionError(
                    f"cannot start {spec.name}: {spec.argv[0]}: {exc.strerror or exc}"
                ) from None
        tty = sys.stdout.isatty()
        while not stop.is_set():
            if end is not None and time.monotonic() >= end:
                break
            for event in supervisor.poll():
                echo(("\n" if tty else "") + event)
            line = status_line(monitor.poll(timeout=1.0), duration)
            if tty:
                sys.stdout.write("\r" + line[:200].ljust(120))
                sys.stdout.flush()
            else:
                echo(line)
            stop.wait(options.status_every_s)
        if tty:
            sys.stdout.write("\n")
        final = monitor.poll(timeout=1.0)
        echo(f"stopping ({reason[0]}): {status_line(final, duration)}")
        if final.status is not None:
            echo(_learner_summary(final.status))
    finally:
        codes = supervisor.stop_all(timeout=options.stop_timeout_s)
        monitor.close()
        session.close()
        router.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    bad = {name: code for name, code in codes.items() if code not in (0, None, -15, 143)}
    try:
        echo("stopped: " + ", ".join(f"{name}={code}" for name, code in codes.items()))
        if bad:
            echo(f"processes that failed: {bad} (see {run_dir / 'logs'})")
        learner = next((spec for spec in plan if spec.service == "learner"), None)
        checkpoint_dir = checkpoint_dir_of(learner.argv, learner.env) if learner else None
        for line in summarize(checkpoint_dir, preset.evaluation, monitor.mean_return):
            echo(line)
    except KeyboardInterrupt:  # every process is already stopped: only the summary is cut short
        echo("seasnake up: interrupted (Ctrl-C) after the processes stopped; evaluation skipped")
        return INTERRUPTED_EXIT
    return 1 if bad else 0


def _learner_summary(status: dict) -> str:
    """The learner's own account: updates, env steps, rejected gradients by reason."""
    gradients = status.get("gradients") if isinstance(status.get("gradients"), dict) else {}
    rejected = gradients.get("rejected") if isinstance(gradients.get("rejected"), dict) else {}
    reasons = ", ".join(f"{k} {v}" for k, v in rejected.items()) if rejected else "none"
    return (
        f"learner: version {status.get('version')}, {status.get('updates')} updates, "
        f"{status.get('env_steps')} env steps, rejected gradients: {reasons}"
    )


def _wait_healthy(
    session: object,
    keys: Keys,
    plan: list[ProcessSpec],
    service: str,
    supervisor: Supervisor,
    stop: threading.Event,
    options: SessionOptions,
) -> None:
    """Wait until ``service`` answers its status key (compose's ``service_healthy``)."""
    spec = next((s for s in plan if s.service == service), None)
    if spec is None or spec.status_key is None:
        return
    key = f"{keys.prefix}/{spec.status_key}"
    end = time.monotonic() + options.health_timeout_s
    while not stop.is_set() and time.monotonic() < end:
        if query_json(session, key, timeout=1.0) is not None:  # type: ignore[arg-type]
            return
        for event in supervisor.poll():
            log.warning(event)
        stop.wait(0.2)
    if not stop.is_set():
        raise SessionError(
            f"{service} did not answer {key} within {options.health_timeout_s:.0f} s "
            f"(see its log in {supervisor.log_dir})"
        )

"""``seasnake replay``: run the replay server, ingest trials into it, ask it for an episode.

``seasnake replay [--data-dir DIR] [--ingest PATH]...`` runs the server (like
``python -m seasnake.services.replay``); ``seasnake replay ingest PATH...`` and ``seasnake replay
sample``
talk to a running one over the bus (``SEASNAKE_ZENOH_CONNECT``, ``SEASNAKE_NAMESPACE``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, NoReturn, TypeVar

import typer

from seasnake.services.replay.__main__ import (
    AllowUnverifiedOption,
    CapacityOption,
    DataDirOption,
    ImportRootOption,
    IngestOption,
    MetricsHostOption,
    MetricsPortOption,
    SegmentBytesOption,
)

EXIT_BAD_INPUT = 2
EXIT_UNAVAILABLE = 3
T = TypeVar("T")

app = typer.Typer(
    help="The replay server: durable transitions and trials, episode and batch sampling.",
    invoke_without_command=True,
)


def _fail(message: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


ConnectOption = Annotated[
    str | None,
    typer.Option("--connect", help="Zenoh endpoints to connect to (env SEASNAKE_ZENOH_CONNECT)."),
]
NamespaceOption = Annotated[
    str | None, typer.Option("--namespace", help="Training namespace (env SEASNAKE_NAMESPACE).")
]


def _ask_server(
    request: Callable[[Any], T], connect: str | None = None, namespace: str | None = None
) -> T:
    """Run ``request(ReplayClient)`` against the running server; a clear exit 3 when no router or
    no server answers."""
    import zenoh

    from seasnake.common.bus import connect_failure_hint, session_scope, zenoh_error_reason
    from seasnake.common.credentials import CredentialsError
    from seasnake.common.keys import Keys
    from seasnake.common.session_file import client_bus
    from seasnake.services.replay.client import ReplayClient, ReplayUnavailable

    # flags, then SEASNAKE_* (SEASNAKE_CREDENTIALS too), then the latest `seasnake up` session
    bus = client_bus(
        "operator", connect=connect, namespace=namespace,
        note=lambda line: typer.echo(line, err=True),
    )  # fmt: skip
    try:
        with session_scope(bus) as session:
            return request(ReplayClient(session, Keys(bus.namespace)))
    except zenoh.ZError as exc:
        router = ",".join(bus.zenoh_connect)
        _fail(
            f"cannot reach the Zenoh router at {router} ({zenoh_error_reason(exc)}); "
            f"{connect_failure_hint(bus)} (check SEASNAKE_ZENOH_CONNECT)",
            EXIT_UNAVAILABLE,
        )
    except CredentialsError as exc:
        _fail(f"{exc}", EXIT_UNAVAILABLE)
    except ReplayUnavailable as exc:
        _fail(f"{exc}; start one with `seasnake replay`", EXIT_UNAVAILABLE)


@app.callback()
def serve_command(
    ctx: typer.Context,
    data_dir: DataDirOption = None,
    ingest: IngestOption = None,
    allow_unverified: AllowUnverifiedOption = False,
    capacity: CapacityOption = None,
    segment_bytes: SegmentBytesOption = None,
    import_root: ImportRootOption = None,
    metrics_port: MetricsPortOption = None,
    metrics_host: MetricsHostOption = None,
) -> None:
    """Run the replay server (without a subcommand) until Ctrl-C / SIGTERM."""
    if ctx.invoked_subcommand is not None:
        return
    from seasnake.services.replay.__main__ import main

    main(data_dir, ingest, allow_unverified, capacity, segment_bytes, import_root, metrics_port,
         metrics_host)  # fmt: skip


@app.command("ingest")
def ingest_command(
    paths: list[Path] = typer.Argument(..., help="Trial databases (.mcap), .snake logs, folders."),
    allow_unverified: bool = typer.Option(
        False, help="Also ingest .snake logs that the importer could not verify."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the server's JSON report."),
    connect: ConnectOption = None,
    namespace: NamespaceOption = None,
) -> None:
    """Ask a running server to ingest files: paths on the server's filesystem, below the folder
    it was started with as --import-root (without one it refuses ingest by path)."""
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        _fail(f"no such file or folder: {', '.join(missing)}")
    report = _ask_server(lambda replay: replay.ingest(paths, allow_unverified), connect, namespace)
    if as_json:
        typer.echo(json.dumps(report))
    else:
        if "error" in report:
            _fail(report["error"])
        typer.echo(
            f"{report['files']} files: {len(report['stored'])} trials stored,"
            f" {len(report['duplicates'])} already stored, {len(report['errors'])} errors"
        )
        for error in report["errors"]:
            typer.echo(f"  {error}", err=True)
    if report.get("errors") or "error" in report:
        raise typer.Exit(EXIT_BAD_INPUT)


@app.command("sample")
def sample_command(
    trial: str = typer.Option(..., "--trial", help="Trial name (the log's file stem)."),
    window: int = typer.Option(..., "--window", help="Window index j (0 = head)."),
    start: int = typer.Option(..., "--start", help="First step k0 (0-based)."),
    length: int = typer.Option(89, "--length", help="Episode length L."),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
    wait: float = typer.Option(
        120.0,
        "--wait",
        min=0,
        help="Seconds to wait while replay holds no trials yet "
        "(a session's replay ingests its databases after it starts serving).",
    ),
    connect: ConnectOption = None,
    namespace: NamespaceOption = None,
) -> None:
    """Ask a running server for one named episode (same output as `seasnake trials episode`)."""
    from seasnake.common.messages.replay import EpisodeRequest

    if window < 0 or start < 0 or length < 1:
        _fail("--window and --start must be >= 0 and --length >= 1")
    request = EpisodeRequest(trial=trial, window=window, start=start, length=length)
    header, arrays = _ask_server(
        lambda replay: replay.sample_episodes(request, wait_s=wait), connect, namespace
    )
    if header.error:
        _fail(header.error)
    states, actions, rewards = arrays["states"][0], arrays["actions"][0], arrays["rewards"][0]
    if as_json:
        document = {
            "states": states.tolist(),
            "actions": actions.tolist(),
            "rewards": rewards.tolist(),
        }
        typer.echo(json.dumps(document, allow_nan=False))
        return
    for t in range(len(actions)):
        state = " ".join(f"{v: .5f}" for v in states[t])
        typer.echo(f"{t:>4}  [{state}]  a={actions[t]}  r={rewards[t]: .3e}")


def register(parent: typer.Typer) -> None:
    """Add ``seasnake replay`` to ``parent``."""
    parent.add_typer(app, name="replay")

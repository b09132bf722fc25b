"""``python -m seasnake.services.replay``: run the replay server until SIGTERM / SIGINT.

Bus settings come from ``SEASNAKE_*`` (see ``common/bus_settings.py``), the server's own from
``SEASNAKE_REPLAY_*`` (``services/replay/settings.py``); flags override both. The flags are
derived from the settings fields (:func:`seasnake.common.settings.option`), so their defaults
and help live in one place. At start the effective settings are written to
``<run dir>/settings/replay.json`` (``SEASNAKE_RUN_DIR``, else the data directory).
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from pathlib import Path
from typing import Annotated

import typer

from seasnake.common.bus import ConnectTimeout, zenoh_error_reason
from seasnake.common.bus_settings import BusSettings
from seasnake.common.settings import option, run_directory, write_effective_settings
from seasnake.services.replay.settings import ReplaySettings


def serve(
    settings: ReplaySettings,
    bus: BusSettings | None = None,
    ingest: list[Path] | None = None,
    allow_unverified: bool = False,
) -> None:
    """Run a replay server in this process until a termination signal arrives."""
    import zenoh

    from seasnake.services.replay.server import ReplayServer

    log = logging.getLogger("seasnake.replay")

    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s", force=True
    )
    # Requests are handed between threads; a short GIL switch interval keeps that hand-off from
    # adding up to 5 ms (the default) to a sample's latency.
    sys.setswitchinterval(0.0005)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    try:
        server = ReplayServer(settings, bus)
    except ValueError as exc:  # an impossible table or rate limiter configuration
        log.error("bad replay configuration: %s", exc)
        raise SystemExit(2) from None
    try:
        write_effective_settings(
            run_directory(fallback=server.data_dir), "replay", settings, server.bus
        )
        started = server.start(ingest_paths=ingest, allow_unverified=allow_unverified, stop=stop)
    except ConnectTimeout as exc:  # (a ConnectionError, so before OSError)
        server.stop()
        router = ",".join(server.bus.zenoh_connect)
        log.error("cannot reach the Zenoh router %s: %s (start one, e.g. `seasnake up`, or set"
                  " SEASNAKE_ZENOH_CONNECT)", router, exc.reason)  # fmt: skip
        raise SystemExit(3) from None
    except OSError as exc:
        server.stop()
        log.error("cannot use the data directory %s: %s (pick another with --data-dir)",
                  settings.data_dir, exc)  # fmt: skip
        raise SystemExit(2) from None
    except zenoh.ZError as exc:  # a declaration refused by the router
        server.stop()
        log.error("the Zenoh session failed: %s", zenoh_error_reason(exc))
        raise SystemExit(3) from None
    metrics = None
    if started and settings.metrics_port is not None:  # Prometheus text (common/metrics.py)
        from seasnake.common.metrics import serve_metrics

        metrics = serve_metrics(settings.metrics_port, settings.metrics_host, server.status,
                                "replay")  # fmt: skip
    try:
        if started:
            # timed: a SIGTERM that lands on one of Zenoh's threads only sets a flag the main
            # thread has to wake up to run the handler for (an untimed wait slept through it)
            while not stop.wait(0.5):
                pass
    finally:
        if metrics is not None:
            metrics.close()
        server.stop()


def settings_from_flags(
    data_dir: Path | None,
    capacity: int | None,
    segment_bytes: int | None,
    import_root: Path | None = None,
    metrics_port: int | None = None,
    metrics_host: str | None = None,
) -> ReplaySettings:
    """The environment's settings with the given flags on top."""
    return ReplaySettings.from_flags(
        data_dir=data_dir, capacity=capacity, segment_bytes=segment_bytes, import_root=import_root,
        metrics_port=metrics_port, metrics_host=metrics_host,
    )  # fmt: skip


# The server's flags, declared once for ``python -m seasnake.services.replay`` and ``seasnake
# replay``; help and defaults come from ReplaySettings.
DataDirOption = Annotated[Path | None, option(ReplaySettings, "data_dir")]
IngestOption = Annotated[
    list[Path] | None,
    typer.Option(help="Trial file (.mcap or .snake) or folder to ingest at start; repeatable."),
]
AllowUnverifiedOption = Annotated[
    bool, typer.Option(help="Also ingest .snake logs that the importer could not verify.")
]
CapacityOption = Annotated[int | None, option(ReplaySettings, "capacity")]
SegmentBytesOption = Annotated[int | None, option(ReplaySettings, "segment_bytes")]
ImportRootOption = Annotated[Path | None, option(ReplaySettings, "import_root")]
MetricsPortOption = Annotated[int | None, option(ReplaySettings, "metrics_port")]
MetricsHostOption = Annotated[str | None, option(ReplaySettings, "metrics_host")]


def main(
    data_dir: DataDirOption = None,
    ingest: IngestOption = None,
    allow_unverified: AllowUnverifiedOption = False,
    capacity: CapacityOption = None,
    segment_bytes: SegmentBytesOption = None,
    import_root: ImportRootOption = None,
    metrics_port: MetricsPortOption = None,
    metrics_host: MetricsHostOption = None,
) -> None:
    """Run the replay server: durable MCAP storage, trial ingest and sampling over Zenoh."""
    serve(
        settings_from_flags(
            data_dir, capacity, segment_bytes, import_root, metrics_port, metrics_host
        ),
        BusSettings(),
        ingest=list(ingest or []),
        allow_unverified=allow_unverified,
    )


if __name__ == "__main__":
    typer.run(main)

"""``seasnake router``: the project's Zenoh router, so a deployment needs no third-party image.

It runs the router the services are clients of (``deploy/compose.yaml``'s ``router`` service, one
per host): listening on ``--listen`` (default every interface, port 7447), and joined to other
hosts' routers with ``--connect`` (router-to-router only: a host's actors and services talk to
their own router, the routers carry the traffic between hosts, and a cut link is retried until it
is back). Multicast scouting stays off, as everywhere in the project, so routers find each other
through the configured endpoints only. It stops cleanly on SIGTERM/SIGINT (as PID 1 in a
container too). Health: ``seasnake status --require router`` exits 0 once it accepts clients.
"""

from __future__ import annotations

import json
import logging
import signal
import threading
from typing import Annotated

import typer

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def _endpoints(text: str | None) -> list[str]:
    return [part.strip() for part in (text or "").split(",") if part.strip()]


def router_config(listen: list[str], connect: list[str]):
    """The router's Zenoh configuration: router mode, the endpoints, no multicast scouting."""
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("router"))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
    return config


def router(
    listen: Annotated[
        str,
        typer.Option(
            envvar="SEASNAKE_ROUTER_LISTEN", help="Endpoints to listen on (comma-separated)."
        ),
    ] = DEFAULT_LISTEN,
    connect: Annotated[
        str,
        typer.Option(
            envvar="SEASNAKE_ROUTER_CONNECT",
            help="Other hosts' routers to join (comma-separated; empty: none).",
        ),
    ] = "",
) -> None:
    """Run a Zenoh router with the project's configuration until SIGTERM / Ctrl-C."""
    import zenoh

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    log = logging.getLogger("seasnake.router")
    listen_on, peers = _endpoints(listen), _endpoints(connect)
    if not listen_on:
        raise typer.BadParameter("--listen needs at least one endpoint")
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    try:
        session = zenoh.open(router_config(listen_on, peers))
    except zenoh.ZError as exc:
        typer.echo(f"error: cannot start the router on {','.join(listen_on)}: {exc}", err=True)
        raise typer.Exit(2) from None
    log.info("router %s listening on %s, joining %s", session.zid(), ",".join(listen_on),
             ",".join(peers) or "no other router")  # fmt: skip
    try:
        stop.wait()
    finally:
        log.info("router stopping")
        session.close()


def register(app: typer.Typer) -> None:
    """Add ``seasnake router`` to ``app``."""
    app.command("router")(router)

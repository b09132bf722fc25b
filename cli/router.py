"""``seasnake router``: the project's Zenoh router, so a deployment needs no third-party image.

It runs the router the services are clients of (``deploy/compose.yaml``'s ``router`` service, one
per host): listening on ``--listen`` (default every interface, port 7447), and joined to other
hosts' routers with ``--connect`` (router-to-router only: a host's actors and services talk to
their own router, the routers carry the traffic between hosts, and a cut link is retried until it
is back). Multicast scouting stays off, as everywhere in the project, so routers find each other
through the configured endpoints only. Secure by default: ``--credentials`` (TLS with client
certificates, the access control of ``common/access_policy.py`` and at most
``--max-gradient-rate`` gradient frames per second from each actor identity on each link), or
``--insecure`` said explicitly. It stops cleanly on SIGTERM/SIGINT (as PID 1 in a
container too). Health: ``seasnake status --require router`` exits 0 once it accepts clients.
"""

from __future__ import annotations

import json
import logging
import signal
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from seasnake.common.bus_settings import DEFAULT_MAX_GRADIENT_RATE, BusSettings, RouterSettings
from seasnake.common.settings import Flag, env_var, settings_command

if TYPE_CHECKING:
    import zenoh


def _endpoints(text: str | None) -> list[str]:
    return [part.strip() for part in (text or "").split(",") if part.strip()]


def router_config(
    listen: list[str],
    connect: list[str],
    credentials: Path | None = None,
    max_gradient_rate: float = DEFAULT_MAX_GRADIENT_RATE,
) -> zenoh.Config:
    """The router's Zenoh configuration: router mode, the endpoints, no multicast scouting.

    With ``credentials`` (the router's folder, or a whole ``seasnake certs`` root): TLS only,
    clients' certificates required (mutual TLS), the access control of ``identities.json`` and
    the per-identity gradient rate limit (``common/bus.py``'s
    :func:`~seasnake.common.bus.router_config`), and the links to other routers made with the
    router's own certificate (their ACL grants the ``router`` role).
    """
    from seasnake.common.bus import router_config as secure_config
    from seasnake.common.bus import router_identity_dir, tls_endpoints

    config = secure_config(listen, credentials, max_gradient_rate=max_gradient_rate)
    if not connect:
        return config
    if credentials is None:
        config.insert_json5("connect/endpoints", json.dumps(connect))
        return config
    directory = router_identity_dir(credentials)
    config.insert_json5("connect/endpoints", json.dumps(tls_endpoints(connect)))
    config.insert_json5(
        "transport/link/tls/connect_certificate", json.dumps(str(directory / "cert.pem"))
    )
    config.insert_json5(
        "transport/link/tls/connect_private_key", json.dumps(str(directory / "key.pem"))
    )
    config.insert_json5("transport/link/tls/verify_name_on_connect", "true")
    return config


@settings_command(
    RouterSettings, "listen", "connect", Flag("insecure", "--insecure"), "max_gradient_rate"
)
def router(
    settings: RouterSettings,
    credentials: Annotated[
        Path | None,
        typer.Option(
            envvar=env_var(BusSettings, "credentials"),
            help="The router's credentials folder (`seasnake certs DIR` makes DIR/router): TLS "
            "with client certificates and access control.",
        ),
    ] = None,
) -> None:
    """Run a Zenoh router with the project's configuration until SIGTERM / Ctrl-C."""
    import zenoh

    from seasnake.common.credentials import CredentialsError

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    log = logging.getLogger("seasnake.router")
    listen_on, peers = _endpoints(settings.listen), _endpoints(settings.connect)
    if not listen_on:
        raise typer.BadParameter("--listen needs at least one endpoint")
    if settings.insecure:
        credentials = None
    elif credentials is None or str(credentials) == "":
        typer.echo(
            "error: seasnake router needs --credentials DIR (made by `seasnake certs`; TLS + "
            "access control) or, on a trusted network only, --insecure",
            err=True,
        )
        raise typer.Exit(2)
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    try:
        session = zenoh.open(
            router_config(listen_on, peers, credentials, settings.max_gradient_rate)
        )
    except CredentialsError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    except zenoh.ZError as exc:
        typer.echo(f"error: cannot start the router on {','.join(listen_on)}: {exc}", err=True)
        raise typer.Exit(2) from None
    rate = settings.max_gradient_rate
    log.info("router %s listening on %s (%s), joining %s", session.zid(), ",".join(listen_on),
             "insecure: open tcp" if credentials is None else f"TLS + ACL from {credentials}, "
             + (f"at most {rate:g} gradients/s per identity and link" if rate else "no rate limit"),
             ",".join(peers) or "no other router")  # fmt: skip
    try:
        # a timed wait: a signal delivered to one of Zenoh's threads only sets a flag the main
        # thread must wake up to see (an untimed wait slept through SIGTERM)
        while not stop.wait(0.5):
            pass
    finally:
        log.info("router stopping")
        session.close()


def register(app: typer.Typer) -> None:
    """Add ``seasnake router`` to ``app``."""
    app.command("router")(router)

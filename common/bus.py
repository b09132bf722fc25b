"""Opening Zenoh sessions and the embedded router.

Services are Zenoh *clients* of one router (a container in ``deploy/compose.yaml``, or the
embedded router that ``seasnake up`` runs in-process). Multicast scouting is off: peers are found
through the configured endpoints only, so tests and trainings on one machine never cross-talk.

Security: with credentials (``BusSettings.credentials``, a folder made by ``seasnake certs`` or
``seasnake up``) a session authenticates with mutual TLS; :func:`router_config` builds the
router's side (TLS listener + the access control and the per-identity gradient rate limit of
``common/access_policy.py``). See ``docs/security.md``.

Always close sessions (``with open_session(...) as s:`` or ``s.close()``): a process that exits
with an open Zenoh session can hang in the library's shutdown.
"""

from __future__ import annotations

import json
import logging
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import zenoh

from seasnake.common.access_policy import acl_config, gradient_rate_limits
from seasnake.common.bus_settings import DEFAULT_MAX_GRADIENT_RATE, DEFAULT_ROUTER, BusSettings
from seasnake.common.credentials import MANIFEST, CredentialsError, Manifest, load_identity

log = logging.getLogger("seasnake.bus")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now (for a router of one's own)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def free_endpoint() -> str:
    """A Zenoh endpoint on a free loopback port."""
    return f"tcp/127.0.0.1:{free_port()}"


def zenoh_error_reason(exc: BaseException) -> str:
    """The readable part of a Zenoh error: its message without the Rust source location
    (``"Unable to connect to any of [...]!  at /root/.cargo/.../orchestrator.rs:447."``)."""
    text = str(exc).strip()
    for separator in ("  at /", " at /"):
        text = text.split(separator)[0]
    return text.strip() or type(exc).__name__


class ConnectTimeout(ConnectionError):
    """No router answered within the connect deadline; ``reason`` is Zenoh's last error."""

    def __init__(self, endpoints: list[str], reason: str) -> None:
        super().__init__(f"no Zenoh router at {','.join(endpoints)}: {reason}")
        self.reason = reason


def _config(mode: str, connect: list[str], listen: list[str]) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(listen))
    return config


def tls_endpoints(endpoints: list[str]) -> list[str]:
    """``tcp/ADDR`` as ``tls/ADDR``: with credentials only TLS is spoken (other protocols are
    refused rather than silently left open)."""
    out = []
    for endpoint in endpoints:
        protocol, sep, address = endpoint.partition("/")
        if protocol == "tcp":
            out.append(f"tls/{address}")
        elif protocol == "tls" and sep:
            out.append(endpoint)
        else:
            raise CredentialsError(f"endpoint {endpoint!r}: a secure bus speaks only tls/")
    return out


def client_config(settings: BusSettings) -> zenoh.Config:
    """The Zenoh config of a client (or peer) session, with mutual TLS when it has credentials."""
    if settings.credentials is None:
        return _config(settings.zenoh_mode, settings.zenoh_connect, settings.zenoh_listen)
    identity = load_identity(settings.credentials)
    config = _config(
        settings.zenoh_mode,
        tls_endpoints(settings.zenoh_connect),
        tls_endpoints(settings.zenoh_listen),
    )
    tls = {
        "root_ca_certificate": str(identity.ca),
        "connect_certificate": str(identity.cert),
        "connect_private_key": str(identity.key),
        "enable_mtls": True,
        "verify_name_on_connect": True,
        "close_link_on_expiration": True,
    }
    config.insert_json5("transport/link/tls", json.dumps(tls))
    return config


def _listening(address: str, timeout_s: float = 0.5) -> bool:
    """Whether something accepts TCP connections at ``HOST:PORT`` (a plain socket, no Zenoh)."""
    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return True
    except (OSError, ValueError):
        return False


def connect_failure_hint(settings: BusSettings) -> str:
    """One sentence on why a session could not open: nobody listens, or a secure router was
    asked without credentials (or with credentials it does not accept)."""
    addresses = [e.partition("/")[2] for e in settings.zenoh_connect if "/" in e]
    if not any(_listening(a) for a in addresses):
        return (
            f"Nothing listens at {', '.join(addresses) or settings.zenoh_connect}: is "
            "`seasnake up` (or a router) running there?"
        )
    if settings.credentials is None:
        return (
            f"Something listens at {', '.join(addresses)} but refuses an open tcp session: a "
            "secure session (the default of `seasnake up`) speaks TLS and needs --credentials "
            "RUN_DIR/credentials/reader (an actor: RUN_DIR/guests); from the directory "
            "`seasnake up` was started in, it is found with no flags (runs/latest-session.json)."
        )
    return (
        f"The router at {', '.join(addresses)} refused the TLS session with the credentials "
        f"{settings.credentials}: are they that session's (RUN_DIR/credentials/...)? A session "
        "started with --insecure speaks open tcp (then pass --insecure)."
    )


def open_session(settings: BusSettings | None = None) -> zenoh.Session:
    """A Zenoh session configured from ``settings`` (default: environment / local router).

    Raises ``zenoh.ZError`` when no router answers (or it refuses these credentials) and
    :class:`~seasnake.common.credentials.CredentialsError` for an unusable credentials folder.
    """
    return zenoh.open(client_config(settings or BusSettings()))


def router_identity_dir(credentials: Path | str) -> Path:
    """The router's folder: ``credentials`` itself, or its ``router/`` (a whole credentials
    root, as ``seasnake certs`` writes it, is accepted too)."""
    path = Path(credentials).expanduser()
    if (path / MANIFEST).is_file():
        return path
    if (path / "router" / MANIFEST).is_file():
        return path / "router"
    raise CredentialsError(
        f"no router credentials at {path}: expected {MANIFEST} with ca.pem, cert.pem and key.pem "
        "(made by `seasnake certs` or `seasnake up`)"
    )


def router_config(
    listen: list[str] | None = None,
    credentials: Path | str | None = None,
    namespace: str = "*",
    max_gradient_rate: float = DEFAULT_MAX_GRADIENT_RATE,
) -> zenoh.Config:
    """The Zenoh config of a router listening on ``listen``.

    With ``credentials`` (the router's folder or a whole credentials root): TLS listeners only
    (``tcp/`` endpoints become ``tls/``), client certificates required and verified against the
    authority (mutual TLS), the access control built from the folder's ``identities.json``
    (``common/access_policy.py``; ``namespace`` limits it to one namespace), and at most
    ``max_gradient_rate`` gradient frames per second from each actor identity on each link,
    the rest dropped in the router (``RouterSettings.max_gradient_rate``; 0: no limit). Without:
    an open ``tcp`` router (``--insecure``), no rate limit (it has no identities).
    ``seasnake up``'s embedded router and ``seasnake router`` both start from this.
    """
    listen = listen or [DEFAULT_ROUTER]
    if credentials is None:
        return _config("router", [], listen)
    directory = router_identity_dir(credentials)
    identity = load_identity(directory)
    manifest = Manifest.load(directory / MANIFEST)
    config = _config("router", [], tls_endpoints(listen))
    tls = {
        "root_ca_certificate": str(identity.ca),
        "listen_certificate": str(identity.cert),
        "listen_private_key": str(identity.key),
        "enable_mtls": True,
        "close_link_on_expiration": True,
    }
    config.insert_json5("transport/link/tls", json.dumps(tls))
    config.insert_json5("access_control", json.dumps(acl_config(manifest, namespace)))
    limits = gradient_rate_limits(manifest, namespace, max_gradient_rate)
    if limits:
        config.insert_json5("downsampling", json.dumps(limits))
    return config


def start_router(
    listen: list[str] | None = None,
    credentials: Path | str | None = None,
    namespace: str = "*",
    max_gradient_rate: float = DEFAULT_MAX_GRADIENT_RATE,
) -> zenoh.Session:
    """Start an in-process Zenoh router (see :func:`router_config`; default: open, on the local
    endpoint).

    Raises ``zenoh.ZError`` if the endpoint is taken (another router already runs there).
    """
    return zenoh.open(router_config(listen, credentials, namespace, max_gradient_rate))


def connect_with_backoff(
    settings: BusSettings,
    stop: threading.Event,
    who: str,
    *,
    timeout_s: float | None = None,
    initial_delay_s: float = 0.2,
    max_delay_s: float = 5.0,
) -> zenoh.Session | None:
    """Open a session, retrying with doubling delays while no router answers (it starts later,
    restarts, or the endpoint is wrong: the log says which endpoint). ``None`` when ``stop`` is
    set first; :class:`ConnectTimeout` once ``timeout_s`` (if given) has passed."""
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    delay = initial_delay_s
    while True:
        try:
            return open_session(settings)
        except zenoh.ZError as exc:
            reason = zenoh_error_reason(exc)
            if deadline is not None and time.monotonic() >= deadline:
                raise ConnectTimeout(settings.zenoh_connect, reason) from None
            log.warning(
                "%s: no router at %s (%s); retrying. %s",
                who, settings.zenoh_connect, reason, connect_failure_hint(settings),
            )  # fmt: skip
        if stop.wait(delay):
            return None
        delay = min(delay * 2, max_delay_s)


@contextmanager
def session_scope(settings: BusSettings | None = None) -> Iterator[zenoh.Session]:
    """Open a session and always close it."""
    session = open_session(settings)
    try:
        yield session
    finally:
        session.close()


def query_bytes(
    session: zenoh.Session, key: str, payload: bytes | None = None, timeout: float = 5.0
) -> list[bytes]:
    """Send a get and return the payloads of the successful replies (errors are skipped)."""
    kwargs: dict[str, Any] = {"timeout": timeout}
    if payload is not None:
        kwargs["payload"] = payload
    replies = []
    for reply in session.get(key, **kwargs):
        if reply.ok is not None:
            replies.append(reply.ok.payload.to_bytes())
    return replies


def query_json(session: zenoh.Session, key: str, timeout: float = 5.0) -> Any | None:
    """The first JSON reply to a get on ``key``, or ``None`` when nothing answers in time."""
    for raw in query_bytes(session, key, timeout=timeout):
        try:
            return json.loads(raw)
        except ValueError:
            continue
    return None


def wait_for_json(
    session: zenoh.Session, key: str, deadline_s: float = 30.0, interval_s: float = 0.2
) -> Any:
    """Poll ``key`` until it answers JSON; raise ``TimeoutError`` after ``deadline_s``."""
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        answer = query_json(session, key, timeout=min(2.0, max(0.1, end - time.monotonic())))
        if answer is not None:
            return answer
        time.sleep(interval_s)
    raise TimeoutError(f"no JSON answer on {key} within {deadline_s:.0f} s")

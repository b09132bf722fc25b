"""Where a running ``seasnake up`` session can be found: its endpoint and its client identities.

``seasnake up`` writes one JSON record, :class:`SessionRecord`, twice: ``<run-dir>/session.json``
and the well-known *latest session* file, ``runs/latest-session.json`` under the directory it
was started in (``SEASNAKE_SESSION_FILE`` names another file). The record holds the router's
endpoint (``tls/...`` for the secure default), the namespace, and the credentials a client of
each kind uses: ``reader`` (``seasnake status``), ``operator`` (``seasnake replay ...``) and
``actors``, a pool of spare actor identities each joining actor claims one of
(``services/actors/identity_pool.py``). The session removes the latest-session file when it ends.

A client that is told nothing (no ``--connect``, no ``--credentials``, neither
``SEASNAKE_ZENOH_CONNECT`` nor ``SEASNAKE_CREDENTIALS``) uses the latest session whose process
is still alive; one told only an endpoint that is that session's address (``tcp/`` or ``tls/``)
takes its credentials too. Anything given explicitly wins. See :func:`client_bus`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ValidationError

from seasnake.common.bus_settings import BusSettings

SESSION_FILE_ENV = "SEASNAKE_SESSION_FILE"
LATEST_SESSION = Path("runs") / "latest-session.json"
RUN_DIR_RECORD = "session.json"
Role = Literal["reader", "operator", "actor"]


class SessionRecord(BaseModel):
    """One running session, as ``seasnake up`` records it."""

    endpoint: str
    namespace: str
    secure: bool
    run_dir: Path
    pid: int
    started_at: float
    reader: Path | None = None
    operator: Path | None = None
    actors: Path | None = None  # a pool folder of spare actor identities
    actor_claims: Path | None = None  # where joining actors lock the identity they hold

    def credentials_for(self, role: Role) -> Path | None:
        return {"reader": self.reader, "operator": self.operator, "actor": self.actors}[role]


def latest_session_path() -> Path:
    """``$SEASNAKE_SESSION_FILE``, else ``runs/latest-session.json`` of the working directory."""
    named = os.environ.get(SESSION_FILE_ENV)
    return Path(named).expanduser() if named else Path.cwd() / LATEST_SESSION


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_session_record(record: SessionRecord) -> Path:
    """Write ``record`` into its run directory and as the latest session; returns the latter."""
    text = record.model_dump_json(indent=2) + "\n"
    _write_atomic(Path(record.run_dir) / RUN_DIR_RECORD, text)
    latest = latest_session_path()
    _write_atomic(latest, text)
    return latest


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it exists
        return True
    return True


def read_latest_session(path: Path | None = None) -> SessionRecord | None:
    """The latest session if its file is readable and its ``seasnake up`` process still runs."""
    path = path or latest_session_path()
    try:
        record = SessionRecord.model_validate(json.loads(path.read_text()))
    except (OSError, ValueError, ValidationError):
        return None
    return record if _alive(record.pid) else None


def remove_session_record(record: SessionRecord) -> None:
    """Remove the latest-session file if it is still this session's (a newer one may own it)."""
    path = latest_session_path()
    try:
        current = json.loads(path.read_text())
    except (OSError, ValueError):
        return
    if current.get("pid") == record.pid and current.get("run_dir") == str(record.run_dir):
        path.unlink(missing_ok=True)


def _address(endpoint: str) -> str:
    return endpoint.partition("/")[2] or endpoint


def client_bus(
    role: Role,
    *,
    connect: str | None = None,
    namespace: str | None = None,
    credentials: str | Path | None = None,
    insecure: bool = False,
    note: Callable[[str], None] | None = None,
) -> BusSettings:
    """The bus settings of a client command: flags, then ``SEASNAKE_*``, then the latest session.

    ``note`` receives one line when the latest session is used (where it came from)."""
    given: dict[str, Any] = {"zenoh_connect": connect, "namespace": namespace}
    if credentials is not None and str(credentials) != "":
        given["credentials"] = credentials
    bus = BusSettings(**{k: v for k, v in given.items() if v is not None})
    if insecure:
        return bus.model_copy(update={"credentials": None})
    if bus.credentials is not None:  # explicit credentials: an explicit session
        return bus
    explicit = connect or os.environ.get("SEASNAKE_ZENOH_CONNECT")
    record = read_latest_session()
    if record is None:
        return bus
    if explicit:
        asked = {_address(e.strip()) for e in explicit.split(",") if e.strip()}
        if asked != {_address(record.endpoint)}:
            return bus  # another router: nothing to add
    update: dict[str, Any] = {"zenoh_connect": [record.endpoint]}
    if namespace is None and not os.environ.get("SEASNAKE_NAMESPACE"):
        update["namespace"] = record.namespace
    identity = record.credentials_for(role) if record.secure else None
    update["credentials"] = identity
    if note is not None:
        how = f"credentials {identity}" if identity else "open tcp bus"
        note(
            f"using the session of {record.run_dir} ({latest_session_path()}): "
            f"{record.endpoint}, namespace {update.get('namespace', bus.namespace)}, {how}"
        )
    return bus.model_copy(update=update)

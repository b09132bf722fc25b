"""Sessions are found, not typed: the latest-session record of ``seasnake up`` and how client
commands resolve their bus from flags, ``SEASNAKE_*`` and that record (common/session_file.py).
The end-to-end check (a real session, ``seasnake status`` and a joining actor with no flags) is
tests/test_readme_commands.py."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from conftest import free_port

from seasnake.common.bus import (
    ConnectTimeout,
    connect_failure_hint,
    connect_with_backoff,
    start_router,
)
from seasnake.common.bus_settings import BusSettings
from seasnake.common.credentials import make_credentials
from seasnake.common.session_file import (
    SESSION_FILE_ENV,
    SessionRecord,
    client_bus,
    read_latest_session,
    remove_session_record,
    write_session_record,
)


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _record(run_dir: Path, pid: int, secure: bool = True) -> SessionRecord:
    creds = run_dir / "credentials"
    return SessionRecord(
        endpoint="tls/127.0.0.1:17001" if secure else "tcp/127.0.0.1:17001",
        namespace="nsx",
        secure=secure,
        run_dir=run_dir,
        pid=pid,
        started_at=1.0,
        reader=creds / "reader" if secure else None,
        operator=creds / "operator" if secure else None,
        actors=run_dir / "guests" if secure else None,
        actor_claims=run_dir / "claims",
    )


@pytest.fixture
def session_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "state" / "latest-session.json"
    monkeypatch.setenv(SESSION_FILE_ENV, str(path))
    for name in ("SEASNAKE_ZENOH_CONNECT", "SEASNAKE_CREDENTIALS", "SEASNAKE_NAMESPACE"):
        monkeypatch.delenv(name, raising=False)
    return path


def test_the_record_is_written_twice_and_removed_only_by_its_session(
    tmp_path: Path, session_file: Path
) -> None:
    run = tmp_path / "run"
    mine = _record(run, os.getpid())
    assert write_session_record(mine) == session_file
    assert SessionRecord.model_validate_json((run / "session.json").read_text()) == mine
    assert read_latest_session() == mine
    newer = _record(tmp_path / "run2", os.getpid())
    write_session_record(newer)
    remove_session_record(mine)  # a newer session owns the file now: it stays
    assert read_latest_session() == newer
    remove_session_record(newer)
    assert not session_file.exists() and read_latest_session() is None
    assert (run / "session.json").is_file()  # the run directory keeps its record


def test_a_dead_sessions_record_is_ignored(tmp_path: Path, session_file: Path) -> None:
    write_session_record(_record(tmp_path / "run", _dead_pid()))
    assert read_latest_session() is None
    bus = client_bus("reader")
    assert bus.zenoh_connect == ["tcp/127.0.0.1:7447"] and bus.credentials is None
    session_file.write_text("{not json")
    assert read_latest_session() is None


def test_no_flags_take_the_latest_session_with_the_roles_identity(
    tmp_path: Path, session_file: Path
) -> None:
    run = tmp_path / "run"
    write_session_record(_record(run, os.getpid()))
    notes: list[str] = []
    reader = client_bus("reader", note=notes.append)
    assert reader.zenoh_connect == ["tls/127.0.0.1:17001"] and reader.namespace == "nsx"
    assert reader.credentials == run / "credentials" / "reader"
    assert len(notes) == 1 and str(run) in notes[0] and str(session_file) in notes[0]
    assert client_bus("operator").credentials == run / "credentials" / "operator"
    assert client_bus("actor").credentials == run / "guests"
    # the endpoint as the README's old command typed it (tcp/, same address): credentials added
    typed = client_bus("actor", connect="tcp/127.0.0.1:17001")
    assert typed.credentials == run / "guests"
    assert client_bus("reader", namespace="other").namespace == "other"


def test_anything_given_explicitly_wins(
    tmp_path: Path, session_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = tmp_path / "run"
    write_session_record(_record(run, os.getpid()))
    other = client_bus("reader", connect="tcp/127.0.0.1:17002")  # another router
    assert other.zenoh_connect == ["tcp/127.0.0.1:17002"] and other.credentials is None
    assert other.namespace == "default"
    own = client_bus("reader", credentials=tmp_path / "mine")
    assert own.credentials == tmp_path / "mine" and own.zenoh_connect == ["tcp/127.0.0.1:7447"]
    assert client_bus("reader", insecure=True).credentials is None
    monkeypatch.setenv("SEASNAKE_ZENOH_CONNECT", "tcp/10.0.0.9:7447")
    assert client_bus("reader").zenoh_connect == ["tcp/10.0.0.9:7447"]
    monkeypatch.delenv("SEASNAKE_ZENOH_CONNECT")
    monkeypatch.setenv("SEASNAKE_CREDENTIALS", str(tmp_path / "env-creds"))
    assert client_bus("reader").credentials == tmp_path / "env-creds"


def test_an_insecure_session_is_found_without_credentials(
    tmp_path: Path, session_file: Path
) -> None:
    write_session_record(_record(tmp_path / "run", os.getpid(), secure=False))
    bus = client_bus("actor")
    assert bus.zenoh_connect == ["tcp/127.0.0.1:17001"] and bus.credentials is None


def test_a_tls_router_asked_without_credentials_says_so_in_one_line(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """The actor's retry loop and ``seasnake status`` name the reason: a secure router, no
    credentials (or credentials it refuses), or nobody there."""

    make_credentials(tmp_path / "c", actors=["a-1"])
    make_credentials(tmp_path / "other", actors=["a-1"])  # another authority
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    nobody = BusSettings(zenoh_connect=[f"tcp/127.0.0.1:{free_port()}"])
    assert connect_failure_hint(nobody).startswith("Nothing listens at 127.0.0.1:")
    router = start_router([endpoint], credentials=tmp_path / "c")
    try:
        plain = BusSettings(zenoh_connect=[endpoint])
        with caplog.at_level(logging.WARNING, logger="seasnake.bus"), pytest.raises(ConnectTimeout):
            connect_with_backoff(plain, threading.Event(), "a-1", timeout_s=1.0)
        lines = [r.getMessage() for r in caplog.records if "retrying" in r.getMessage()]
        assert lines and all("\n" not in line for line in lines)
        assert "speaks TLS and needs --credentials" in lines[0], lines[0]
        wrong = BusSettings(zenoh_connect=[endpoint], credentials=tmp_path / "other" / "a-1")
        assert "refused the TLS session with the credentials" in connect_failure_hint(wrong)
    finally:
        router.close()


def test_up_maps_a_tcp_listen_to_tls_and_turns_tensorboard_on(tmp_path: Path) -> None:
    port = free_port()
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "up", "--print-plan", "--listen",
         f"tcp/127.0.0.1:{port}", "--run-dir", str(tmp_path / "run")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert f"listens on tls/127.0.0.1:{port} (add --insecure" in result.stderr
    plan = json.loads(result.stdout)
    assert {p["env"]["SEASNAKE_ZENOH_CONNECT"] for p in plan} == {f"tls/127.0.0.1:{port}"}
    learner = next(p for p in plan if p["service"] == "learner")
    assert learner["env"]["SEASNAKE_LEARNER_TENSORBOARD_DIR"] == str(
        (tmp_path / "run").resolve() / "tensorboard" / "learner"
    )
    assert all("SEASNAKE_LEARNER_TENSORBOARD_DIR" not in p["env"] for p in plan if p is not learner)
    off = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "up", "--print-plan", "--no-tensorboard",
         "--insecure", "--listen", f"tcp/127.0.0.1:{port}", "--run-dir", str(tmp_path / "r2")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert off.returncode == 0 and "listens on tls" not in off.stderr, off.stderr
    assert all("SEASNAKE_LEARNER_TENSORBOARD_DIR" not in p["env"] for p in json.loads(off.stdout))

"""The CLI's own bad input: every user mistake is one clear line naming what was wrong (and a
non-zero exit), never a Python traceback. Real commands in subprocesses; the replay cases
against a real server holding one hardware trial."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import free_port
from processes import REPO, stop, wait_until
from replay_helpers import start_server

from seasnake.common.bus import query_json
from seasnake.common.keys import Keys


def seasnake(*args: str, env: dict[str, str] | None = None, timeout: float = 240) -> tuple:
    done = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", *args],
        cwd=REPO, env=env or dict(os.environ), capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip
    return done.returncode, done.stdout + done.stderr


def assert_clear(code: int, output: str, *mentions: str) -> None:
    assert code != 0, output
    assert "Traceback" not in output, output
    for mention in mentions:
        assert mention in output, (mention, output)


@pytest.mark.parametrize(
    ("args", "mentions"),
    [
        (["status", "--timeout", "-1"], ["--timeout"]),
        (["status", "--timeout", "nan"], ["--timeout"]),
        (["status", "--namespace", "a/b"], ["--namespace", "a/b"]),
        (["status", "--connect", "nonsense"], ["nonsense"]),
        (["up", "--duration", "-1"], ["--duration"]),
        (["up", "--run-dir", "/proc/nope", "--duration", "1"], ["/proc/nope"]),
        (["up", "--namespace", "a b"], ["--namespace"]),
        (["up", "--max-gradient-rate", "-1"], ["--max-gradient-rate"]),
        (["router", "--insecure", "--max-gradient-rate", "-1"], ["--max-gradient-rate"]),
        (["replay", "sample", "--trial", "t", "--window", "0", "--start", "0", "--namespace",
          "a/b"], ["--namespace"]),
        (["actor", "env", "--env-kwargs", "{not json"], ["--env-kwargs"]),
        (["actor", "env", "--env", "seasnake/SnakeTarget-v0", "--env-kwargs", '{"camera": true}',
          "--explore"], ["--env-kwargs", "Dict (image, state)", "camera=false"]),
    ],
)  # fmt: skip
def test_bad_options_are_one_clear_line(
    args: list[str], mentions: list[str], capsys, monkeypatch
) -> None:
    """In-process, through the real entry point (``seasnake`` = ``cli.app:main``): a mistake
    ends in SystemExit with a message; any other exception would be the traceback a user sees."""
    from seasnake.cli.app import main

    port = free_port()  # nothing listens there: a command that got past its checks fails fast
    monkeypatch.setenv("SEASNAKE_ZENOH_CONNECT", f"tcp/127.0.0.1:{port}")
    if args[0] == "up":
        args = [*args, "--listen", f"tcp/127.0.0.1:{port}"]
    monkeypatch.setattr(sys, "argv", ["seasnake", *args])
    monkeypatch.setenv("COLUMNS", "200")  # typer's error box wraps long lines otherwise
    with pytest.raises(SystemExit) as info:
        main()
    captured = capsys.readouterr()
    assert_clear(info.value.code or 0, captured.out + captured.err, *mentions)
    assert _router_children() == []  # a session that failed to start closed its router child


def test_a_bad_router_setting_in_the_environment_stops_up_before_its_router(
    capsys, monkeypatch
) -> None:
    """``seasnake up``'s router child reads ``SEASNAKE_ROUTER_*``: a bad value there is named
    before anything starts (not a router that exits and a hint about a busy endpoint)."""
    from seasnake.cli.app import main

    monkeypatch.setenv("SEASNAKE_ROUTER_MAX_GRADIENT_RATE", "fast")
    argv = ["seasnake", "up", "--listen", f"tcp/127.0.0.1:{free_port()}", "--duration", "1"]
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setenv("COLUMNS", "200")
    with pytest.raises(SystemExit) as info:
        main()
    captured = capsys.readouterr()
    assert_clear(info.value.code or 0, captured.out + captured.err,
                 "SEASNAKE_ROUTER_MAX_GRADIENT_RATE 'fast'")  # fmt: skip
    assert _router_children() == []


def _router_children() -> list[int]:
    """Pids of this process's children that run the launcher's router (``router_child``)."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            command = (entry / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == os.getpid() and b"router_child" in command:
            found.append(int(entry.name))
    return found


@pytest.fixture(scope="module")
def replay_with_a_trial(zenoh_router: str, hardware_trials: Path, tmp_path_factory):
    log = min(hardware_trials.rglob("*.snake"), key=lambda p: p.stat().st_size)
    namespace = "clierrors"
    env = {**os.environ, "SEASNAKE_ZENOH_CONNECT": zenoh_router, "SEASNAKE_NAMESPACE": namespace}
    proc = start_server(env, tmp_path_factory.mktemp("replay"), "--ingest", str(log))
    from seasnake.common.bus import open_session
    from seasnake.common.bus_settings import BusSettings

    try:
        with open_session(BusSettings(zenoh_connect=[zenoh_router], namespace=namespace)) as s:
            wait_until(
                lambda: (r := query_json(s, Keys(namespace).replay_status, 1.0))
                and r["trials"] == 1,
                60, what="the ingested trial",
            )  # fmt: skip
        yield env, log.stem
    finally:
        stop(proc)


@pytest.mark.parametrize(
    ("extra", "mentions"),
    [
        (["--window", "99"], ["window"]),
        (["--window", "0", "--length", "100000000"], ["length"]),
        (["--window", "0", "--start", "99999999"], ["from step 99999999"]),
        (["--window", "-1"], ["--window"]),
    ],
)
def test_replay_sample_out_of_range_is_a_clear_error(replay_with_a_trial, extra, mentions):
    env, trial = replay_with_a_trial
    args = ["replay", "sample", "--trial", trial, "--start", "0", *extra]
    code, output = seasnake(*args, env=env)
    assert_clear(code, output, *mentions)


def test_replay_sample_takes_connect_and_namespace(replay_with_a_trial, zenoh_router: str):
    env, trial = replay_with_a_trial
    bare = {k: v for k, v in env.items() if not k.startswith("SEASNAKE_")}
    code, output = seasnake(
        "replay", "sample", "--trial", trial, "--window", "0", "--start", "0", "--length", "3",
        "--connect", zenoh_router, "--namespace", "clierrors", env=bare,
    )  # fmt: skip
    assert code == 0, output
    assert len(output.strip().splitlines()) == 3, output

"""`seasnake status`: the same document as a raw Zenoh get, a table, and exit 1 when alone."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest
import zenoh
from processes import REPO, start, stop, wait_until

from seasnake.common.bus import query_json
from seasnake.common.codec import encode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket
from seasnake.services.learner.service import LearnerService
from seasnake.services.learner.settings import LearnerSettings

REPLAY_STATUS = {"service": "replay", "episodes": 3, "tables": {"online": 5, "offline": 2}}

# Back-to-back 23 KB puts with the default congestion control (DROP) can be lost in
# transit; a sender that must not lose gradients blocks instead.
BLOCK = {"congestion_control": zenoh.CongestionControl.BLOCK}


def _seasnake(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", *args],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.fixture
def services(bus_settings, bus_session):
    """A real learner (in a thread of this process) and a replay status queryable."""
    keys = Keys(bus_settings.namespace)
    learner = LearnerService(LearnerSettings(), bus_settings)
    thread = threading.Thread(target=learner.run, daemon=True)
    thread.start()
    replay = bus_session.declare_queryable(
        keys.replay_status, lambda q: q.reply(q.key_expr, json.dumps(REPLAY_STATUS).encode())
    )
    try:
        wait_until(lambda: query_json(bus_session, keys.learner_status, 1.0), what="learner")
        n = learner.algorithm.num_params
        for seq in range(2):
            packet = GradientPacket(actor_id="cli", seq=seq, weights_version=0)
            frame = encode(packet, {"grad": np.ones(n, "f4")})
            bus_session.put(keys.learner_gradients_from("cli"), frame, **BLOCK)
        wait_until(lambda: learner.status()["updates"] == 2, what="two updates")
        yield keys
    finally:
        replay.undeclare()
        learner.stop()
        thread.join(timeout=20)
        assert not thread.is_alive()


def _raw_get(endpoint: str, key: str) -> dict:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    try:
        (reply,) = list(session.get(key, timeout=3.0))
        return json.loads(reply.ok.payload.to_bytes())
    finally:
        session.close()


def test_json_output_agrees_with_a_raw_get(services, bus_env, zenoh_router: str) -> None:
    result = _seasnake("status", "--json", env=bus_env)
    assert result.returncode == 0, result.stderr
    shown = json.loads(result.stdout)
    raw = _raw_get(zenoh_router, services.learner_status)
    steady = ("version", "updates", "gradients", "env_steps", "config", "model", "namespace")
    assert {k: shown["learner"][k] for k in steady} == {k: raw[k] for k in steady}
    assert raw["version"] == 2 and raw["gradients"]["applied"] == 2
    assert [a["id"] for a in shown["learner"]["actors"]] == ["cli"]
    assert shown["replay"] == REPLAY_STATUS


def test_table_shows_both_services(services, bus_env) -> None:
    result = _seasnake("status", env=bus_env)
    assert result.returncode == 0, result.stderr
    for text in ("Learner", "version", "Actors (1)", "cli", "Replay", "tables.online", "5"):
        assert text in result.stdout, result.stdout


def test_nothing_answering_exits_1_with_a_clear_message(bus_env, namespace: str) -> None:
    result = _seasnake("status", "--json", "--timeout", "1", env=bus_env)
    assert result.returncode == 1
    assert json.loads(result.stdout) == {"learner": None, "replay": None}
    assert "nothing answered" in result.stderr and namespace in result.stderr
    assert "SEASNAKE_ZENOH_CONNECT" in result.stderr


def test_watch_refreshes_until_interrupted(services, bus_env, tmp_path) -> None:
    out = tmp_path / "watch.txt"
    with out.open("wb") as handle:
        proc = start(
            ["-m", "seasnake.cli.app", "status", "--watch", "--interval", "0.2"],
            env=bus_env,
            stdout=handle,
        )
        try:
            wait_until(lambda: out.read_text().count("Learner") >= 2, what="two refreshes")
        finally:
            stop(proc, signal.SIGINT)
    assert proc.returncode == 0
    assert "Replay" in out.read_text()


def test_learner_writes_tensorboard_scalars(bus_settings, tmp_path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    learner = LearnerService(
        LearnerSettings(tensorboard_dir=tmp_path, tensorboard_every_s=0.1), bus_settings
    )
    thread = threading.Thread(target=learner.run, daemon=True)
    thread.start()

    def tags() -> list[str]:
        events = EventAccumulator(str(tmp_path))
        events.Reload()
        return events.Tags()["scalars"]

    try:
        found = wait_until(lambda: "learner/updates_per_s" in tags() and tags(), what="scalars")
    finally:
        learner.stop()
        thread.join(timeout=20)
    assert {"learner/received", "learner/rejected", "learner/actors_alive"} <= set(found)


def test_no_router_is_a_clear_error() -> None:
    from conftest import free_port

    env = dict(os.environ, SEASNAKE_ZENOH_CONNECT=f"tcp/127.0.0.1:{free_port()}")
    result = _seasnake("status", env=env)
    assert result.returncode == 1
    assert "cannot reach the Zenoh router" in result.stderr and "Traceback" not in result.stderr


def test_the_actor_table_shows_whole_ids_and_kinds_at_80_columns() -> None:
    from rich.console import Console

    from seasnake.cli.status import learner_tables

    long_id = "offline-window-3-seasnake-ci-4242"
    doc = {
        "version": 4,
        "actors": [
            {"id": long_id, "kind": "window", "alive": True, "packets": 7},
            {"id": "recorder-0", "kind": "unknown", "alive": True, "packets": 0},
        ],
    }
    for width in (80, 140):  # one line per actor, then a table
        console = Console(width=width, record=True, force_terminal=False)
        for table in learner_tables(doc):
            console.print(table)
        text = console.export_text()
        assert "…" not in text
        assert long_id in text, text
        assert "no gradient received yet" in text and "window" in text
        assert all(len(line) <= width for line in text.splitlines())
        assert "packets" in text and "last seen" in text

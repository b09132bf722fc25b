"""kill -9 and a restart: the learner continues from its last checkpoint, weights and all."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import zenoh
from processes import start, stop, wait_until

from seasnake.common.bus import query_bytes, query_json
from seasnake.common.checkpoints import (
    checkpoint_name,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    load_policy,
)
from seasnake.common.codec import decode, encode
from seasnake.common.messages.learner import GradientPacket, WeightsMessage

# Back-to-back 23 KB puts with the default congestion control (DROP) can be lost in
# transit; a sender that must not lose gradients blocks instead.
BLOCK = {"congestion_control": zenoh.CongestionControl.BLOCK}


def _start(bus_env: dict[str, str], directory: Path):
    return start(
        [
            "-m",
            "seasnake.services.learner",
            "--checkpoint-dir",
            str(directory),
            "--checkpoint-every-updates",
            "5",
            "--checkpoint-every-s",
            "0",
            "--keep-checkpoints",
            "2",
        ],
        env=bus_env,
    )


def _status(session, keys, predicate, what: str) -> dict:
    def check() -> dict | None:
        doc = query_json(session, keys.learner_status, timeout=1.0)
        return doc if doc is not None and predicate(doc) else None

    return wait_until(check, deadline_s=60, what=what)


def _send(session, keys, seqs: range, version: int) -> None:
    rng = np.random.default_rng(seqs.start)
    for seq in seqs:
        grad = rng.standard_normal(5834).astype(np.float32)
        packet = GradientPacket(actor_id="crash-test", seq=seq, weights_version=version)
        key = keys.learner_gradients_from(packet.actor_id)
        session.put(key, encode(packet, {"grad": grad}), **BLOCK)


def test_kill_9_then_restart_resumes_from_the_checkpoint(
    bus_env, bus_session, bus_settings, tmp_path: Path
) -> None:
    from seasnake.common.keys import Keys

    keys = Keys(bus_settings.namespace)
    proc = _start(bus_env, tmp_path)
    try:
        _status(bus_session, keys, lambda d: True, "the learner to answer")
        _send(bus_session, keys, range(12), version=0)
        doc = _status(
            bus_session,
            keys,
            lambda d: d["version"] == 12 and (d["checkpoint"]["version"] or 0) == 10,
            "12 updates and the checkpoint of version 10",
        )
        assert doc["checkpoint"]["path"].endswith(".pt")
        first_run = doc["learner_id"]
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=20)
    assert proc.returncode == -signal.SIGKILL
    assert [load_checkpoint(p)["version"] for p in list_checkpoints(tmp_path)] == [5, 10]
    checkpoint = latest_checkpoint(tmp_path)
    assert checkpoint is not None
    expected = load_policy(checkpoint).flat_params()
    # A damaged newer file (disk corruption; our own writes are atomic) is set aside, not used.
    damaged = tmp_path / checkpoint_name(11)
    damaged.write_bytes(b"PK\x03\x04 torn")

    proc = _start(bus_env, tmp_path)
    try:
        doc = _status(bus_session, keys, lambda d: True, "the restarted learner")
        assert doc["version"] == 10 and doc["updates"] == 10
        assert doc["resumed_from"] == str(checkpoint)
        assert not damaged.exists() and damaged.with_name(damaged.name + ".corrupt").exists()
        header, arrays = decode(query_bytes(bus_session, keys.learner_weights)[0], WeightsMessage)
        assert header.version == 10
        assert header.learner_id == doc["learner_id"] != first_run  # actors can see the restart
        assert arrays["params"].tobytes() == expected.tobytes()

        # The seen sequences survived too: seq 3 again is a duplicate; 12..14 are new.
        _send(bus_session, keys, range(3, 4), version=10)
        _send(bus_session, keys, range(12, 15), version=10)
        doc = _status(
            bus_session,
            keys,
            lambda d: d["version"] == 13 and d["gradients"]["rejected"].get("duplicate") == 1,
            "three more updates and one duplicate",
        )
    finally:
        output = stop(proc, signal.SIGTERM)
    assert proc.returncode == 0, output
    final = latest_checkpoint(tmp_path)
    assert final is not None and load_checkpoint(final)["version"] == 13
    assert len(list_checkpoints(tmp_path)) == 2

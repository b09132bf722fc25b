"""The replay server as a real process on a real router: inserts, retries, bad input, sampling,
rate limiting, capacity, and recovery after kill -9 and from a corrupt file."""

from __future__ import annotations

import json
import signal
import threading
from collections import Counter

import numpy as np
import processes
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from replay_helpers import client, running_server, start_server, transition_arrays, wait_status

from seasnake.common.codec import encode
from seasnake.common.keys import Keys
from seasnake.common.messages.replay import (
    EpisodeRequest,
    InsertAck,
    TransitionBatch,
    TransitionRequest,
)
from seasnake.services.replay.client import ReplayClient, ReplayUnavailable
from seasnake.services.replay.records import TransitionBlock
from seasnake.services.replay.recovery import scan_segment
from seasnake.services.replay.storage import SEGMENT_DIR, SegmentWriter


def test_inserts_retries_bad_input_and_sampling(bus_env, bus_session, namespace, tmp_path):
    with running_server(bus_env, tmp_path / "data"):
        replay = client(bus_session, namespace)
        wait_status(replay, lambda s: True, "the replay status")
        for seq in range(4):
            ack = replay.insert(
                transition_arrays(256, tag=seq), actor_id="a1", seq=seq, env_id="e7"
            )
            assert (ack.status, ack.count, ack.seq) == ("stored", 256, seq)
        retry = replay.insert(transition_arrays(256, tag=1), actor_id="a1", seq=1, env_id="e7")
        assert retry.status == "duplicate"
        other = replay.insert(
            transition_arrays(10, obs_dim=3),
            actor_id="b",
            seq=1,
            env_id="e3",
            actor_kind="recorder",
        )
        assert other.status == "stored"

        bad = transition_arrays(8)
        bad["obs"][3, 2] = np.inf
        assert replay.insert(bad, actor_id="x", seq=0).reason == "non_finite"
        wrong_dim = replay.insert(transition_arrays(8, obs_dim=5), actor_id="x", seq=1, env_id="e7")
        assert (wrong_dim.status, wrong_dim.reason) == ("rejected", "bad_shape")
        assert replay.insert_frame(b"garbage").reason == "bad_frame"
        patched = encode(TransitionBatch(actor_id="x", seq=2), transition_arrays(4))
        patched = patched.replace(b'"version":1', b'"version":9', 1)
        assert replay.insert_frame(patched).reason == "unknown_version"

        assert replay.stream_ready(30, actor_id="s")
        for seq in range(3):  # fire and forget, one of them a repeat
            replay.stream(
                transition_arrays(100, tag=50 + seq), actor_id="s", seq=min(seq, 1), env_id="e7"
            )
        status = wait_status(
            replay,
            lambda s: s["transitions"] == 4 * 256 + 10 + 200 and s["duplicates"] == 2,
            "the streamed batches",
        )
        assert status["rejected"] == {
            "non_finite": 1,
            "bad_shape": 1,
            "bad_frame": 1,
            "unknown_version": 1,
        }
        assert status["duplicates"] == 2 and status["files"] == 1 and status["bytes"] > 0
        assert status["transitions_stored"] == 1234 and status["data_dir"].endswith("data")

        header, arrays = replay.sample_transitions(TransitionRequest(count=64, env_id="e7", seed=3))
        assert header.error == "" and arrays["obs"].shape == (64, 7)
        assert set(np.unique(arrays["reward"])) <= {0.0, 1.0, 2.0, 3.0, 50.0, 51.0}
        header, arrays = replay.sample_transitions(
            TransitionRequest(count=5, env_id="e3", actor_kind="recorder")
        )
        assert arrays["obs"].shape == (5, 3)
        header, _ = replay.sample_transitions(TransitionRequest(count=5))
        assert "filter by env_id" in header.error
        header, _ = replay.sample_episodes(EpisodeRequest(count=1))
        assert header.error.startswith("rate_limited")  # no trials yet
        replay.close()
    (segment,) = (tmp_path / "data" / SEGMENT_DIR).glob("*.mcap")
    scan = scan_segment(segment.read_bytes())
    assert scan.complete and sorted(b.key for b in scan.blocks) == sorted(
        [("a1", s) for s in range(4)] + [("b", 1), ("s", 0), ("s", 1)]
    )


def test_a_replay_process_that_crashes_fails_the_test(bus_env, tmp_path):
    """The harness reports a server that died (here: its data directory is a file, exit 2)
    instead of passing quietly."""
    occupied = tmp_path / "occupied"
    occupied.write_text("a file, not a directory")
    crashed = pytest.raises(processes.ServiceCrashed, match="exited with 2")
    with crashed as caught, running_server(bus_env, occupied) as proc:
        proc.wait(timeout=120)
    assert "cannot use the data directory" in str(caught.value)


def test_rate_limits_and_capacity(bus_env, bus_session, namespace, tmp_path):
    env = dict(
        bus_env,
        SEASNAKE_REPLAY_MIN_TRANSITIONS="256",
        SEASNAKE_REPLAY_SAMPLES_PER_INSERT="1",
        SEASNAKE_REPLAY_SPI_ERROR_BUFFER="1",
        SEASNAKE_REPLAY_SAMPLE_TIMEOUT_S="0.2",
        SEASNAKE_REPLAY_CAPACITY="600",
    )
    with running_server(env, tmp_path / "data"):
        replay = client(bus_session, namespace)
        wait_status(replay, lambda s: True, "the replay status")
        header, _ = replay.sample_transitions(TransitionRequest(count=8))
        assert header.error.startswith("rate_limited") and "needs 256" in header.error
        for seq in range(2):
            assert replay.insert(transition_arrays(256), actor_id="a", seq=seq).status == "stored"
        header, arrays = replay.sample_transitions(TransitionRequest(count=200))
        assert header.error == "" and len(arrays["reward"]) == 200
        header, _ = replay.sample_transitions(TransitionRequest(count=100))
        assert "samples per insert" in header.error  # budget: 1 * (512 - 256) + 1 = 257
        assert replay.insert(transition_arrays(256), actor_id="a", seq=2).status == "stored"
        header, _ = replay.sample_transitions(TransitionRequest(count=100))
        assert header.error == ""
        status = replay.status()
        assert status["transitions"] == 600 and status["evicted"] == 768 - 600
        assert status["transitions_stored"] == 768 and status["rate_limited"] == 2
        replay.close()


def test_kill_9_loses_no_acknowledged_insert(bus_env, bus_session, namespace, tmp_path):
    data = tmp_path / "data"
    replay = client(bus_session, namespace)
    proc = start_server(bus_env, data)
    acked: list[int] = []
    attempted: list[int] = []
    try:
        wait_status(replay, lambda s: True, "the replay status")

        def insert_forever():
            seq = 0
            while True:
                attempted.append(seq)
                try:
                    ack = ReplayClient(bus_session, Keys(namespace), timeout=2.0).insert(
                        transition_arrays(64, tag=seq), actor_id="k", seq=seq
                    )
                except ReplayUnavailable:
                    return
                if ack.status != "stored":
                    return
                acked.append(seq)
                seq += 1

        inserter = threading.Thread(target=insert_forever)
        inserter.start()
        processes.wait_until(lambda: len(acked) >= 40, 30, 0.01, what="40 acknowledged inserts")
        processes.stop(proc, sig=signal.SIGKILL)
        inserter.join(timeout=30)
        assert not inserter.is_alive()
    finally:
        processes.stop(proc)
    assert len(acked) >= 40
    with running_server(bus_env, data):
        status = wait_status(replay, lambda s: True, "the restarted server")
        assert status["transitions"] >= 64 * len(acked)
        for seq in acked:
            assert replay.insert(transition_arrays(64, tag=seq), actor_id="k", seq=seq).status == (
                "duplicate"
            )
        for seq in attempted:  # in-flight ones may or may not have been stored: never twice
            replay.insert(transition_arrays(64, tag=seq), actor_id="k", seq=seq)
        status = replay.status()
        assert status["transitions"] == 64 * len(attempted)
        assert status["duplicates"] >= len(acked)
        assert status["recovery"]["truncated"]  # the killed writer's segment had no footer
        replay.close()
    for path in sorted((data / SEGMENT_DIR).glob("*.mcap")):  # all complete MCAP files again
        with open(path, "rb") as stream:
            assert make_reader(stream).get_summary() is not None


def test_corrupt_and_torn_files_on_start(bus_env, bus_session, namespace, tmp_path):
    data = tmp_path / "data"
    segments = data / SEGMENT_DIR
    writer = SegmentWriter(segments, segment_bytes=1 << 30)
    for seq in range(3):
        writer.write([TransitionBlock("w", "env", "", seq, transition_arrays(32, tag=seq))])
        writer.commit(fsync=False)  # never finished: a writer that died
    (segments / "transitions-000007.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\xff" * 64)
    (data / "trials").mkdir()
    (data / "trials" / "trials-000002.mcap").write_bytes(b"not a trial database")
    with running_server(bus_env, data):
        replay = client(bus_session, namespace)
        status = wait_status(replay, lambda s: True, "the replay status")
        assert status["transitions"] == 96
        recovery = status["recovery"]
        assert [q["file"].rsplit("/", 1)[1] for q in recovery["quarantined"]] == [
            "transitions-000007.mcap",
            "trials-000002.mcap",
        ]
        assert recovery["truncated"][0]["messages"] == 3
        assert recovery["transitions"] == 96  # reported after the server indexed and dropped them
        ack = replay.insert(transition_arrays(32), actor_id="w", seq=3)
        assert ack.status == "stored"
        assert replay.insert(transition_arrays(32), actor_id="w", seq=0).status == "duplicate"
        replay.close()
    assert (data / "quarantine" / "transitions-000007.mcap.reason").read_text().strip()


def test_random_payloads_are_rejected_and_counted(bus_env, bus_session, namespace, tmp_path):
    valid = encode(TransitionBatch(actor_id="f", seq=0), transition_arrays(4))
    mutated = st.tuples(st.integers(0, len(valid) - 1), st.integers(1, 255)).map(
        lambda change: (
            valid[: change[0]] + bytes([valid[change[0]] ^ change[1]]) + valid[change[0] + 1 :]
        )
    )
    replies: list[InsertAck] = []
    with running_server(bus_env, tmp_path / "data"):
        replay = client(bus_session, namespace)
        wait_status(replay, lambda s: True, "the replay status")

        @settings(max_examples=60, deadline=None, database=None)
        @given(st.one_of(st.binary(max_size=200), mutated, st.just(valid[:-3])))
        def send(payload: bytes) -> None:
            ack = replay.insert_frame(payload)
            replies.append(ack)
            assert ack.status in ("rejected", "stored", "duplicate")
            assert ack.status != "rejected" or ack.reason

        send()
        status = replay.status()
        rejected = [ack.reason for ack in replies if ack.status == "rejected"]
        assert sum(status["rejected"].values()) == len(rejected) > 30
        assert status["rejected"] == dict(Counter(rejected))
        # a header declaring an array too big to build (2**32 x 2**32 wraps to 0 elements in
        # int64) is refused like any other bad frame, and the writer keeps serving inserts
        header_len = int.from_bytes(valid[5:9], "little")
        header = json.loads(valid[9 : 9 + header_len])
        header["arrays"][0]["shape"] = [2**32, 2**32]
        raw = json.dumps(header).encode()
        giant = valid[:5] + len(raw).to_bytes(4, "little") + raw + valid[9 + header_len :]
        ack = replay.insert_frame(giant)
        assert (ack.status, ack.reason) == ("rejected", "bad_array")
        good = replay.insert(transition_arrays(16), actor_id="after", seq=0)
        assert good.status == "stored"
        replay.close()


def test_pipelined_acked_inserts_come_back_in_order(bus_env, bus_session, namespace, tmp_path):
    frames = [
        encode(TransitionBatch(actor_id="p", seq=seq % 5, env_id="e7"), transition_arrays(16))
        for seq in range(7)  # seqs 0..4, then 0 and 1 again
    ]
    with running_server(bus_env, tmp_path / "data"):
        replay = client(bus_session, namespace)
        wait_status(replay, lambda s: True, "the replay status")
        acks = replay.insert_many(frames, in_flight=4)
        assert [(a.status, a.seq) for a in acks] == [("stored", s) for s in range(5)] + [
            ("duplicate", 0), ("duplicate", 1),
        ]  # fmt: skip
        assert replay.status()["transitions"] == 5 * 16
        replay.close()


def test_the_server_waits_for_a_router_that_starts_later(bus_env, bus_session, tmp_path):
    """Replay retries the router with backoff (it used to exit at once): once a retry is in
    its log, a router starts on the endpoint and the server comes up on it."""
    endpoint = processes.free_endpoint()
    env = dict(bus_env, SEASNAKE_ZENOH_CONNECT=endpoint)
    log_path = tmp_path / "replay.log"
    with open(log_path, "wb") as log_file:
        proc = processes.start(
            ["-m", "seasnake.services.replay", "--data-dir", str(tmp_path / "data")],
            env=env, stdout=log_file,
        )  # fmt: skip
    try:
        processes.wait_until(lambda: b"retrying" in log_path.read_bytes(), 60, what="a retry")
        assert proc.poll() is None
        with processes.router(endpoint):
            from seasnake.common.bus import open_session
            from seasnake.common.bus_settings import BusSettings

            bus = BusSettings(zenoh_connect=[endpoint], namespace=bus_env["SEASNAKE_NAMESPACE"])
            with open_session(bus) as session:
                replay = ReplayClient(session, Keys(bus.namespace), timeout=5.0)
                status = wait_status(replay, lambda s: True, "the server on the late router", 60)
                assert status["service"] == "replay"
            processes.stop(proc)
        assert proc.returncode == 0, log_path.read_text()
    finally:
        processes.stop(proc)

"""Fire-and-forget transitions (``replay/stream``) reach the disk as docs/protocol.md promises:
flushed to the OS at once, fsynced by the ``SEASNAKE_REPLAY_STREAM_FSYNC_S`` timer (1 s) when no
acknowledged insert comes, or with the next acknowledged group when one does. Real server
processes; the server's ``durability`` status shows every fsync."""

from __future__ import annotations

import signal

import processes
from replay_helpers import client, running_server, start_server, transition_arrays, wait_status

from seasnake.services.replay.client import ReplayClient

BATCHES, ROWS = 12, 32


def _stream_all(replay: ReplayClient, actor_id: str) -> dict:
    """Stream the batches and wait until the server has written every one of them."""
    assert replay.stream_ready(30, actor_id=actor_id)
    for seq in range(BATCHES):
        replay.stream(transition_arrays(ROWS, tag=seq), actor_id=actor_id, seq=seq, env_id="e7")
    return wait_status(
        replay, lambda s: s["transitions_stored"] == BATCHES * ROWS, "the streamed batches"
    )


def test_streamed_batches_are_fsynced_by_the_timer_and_survive_kill_9(
    bus_env, bus_session, namespace, tmp_path
):
    """No ack is ever asked for: only the stream timer can fsync these batches. Its deadline is
    a few intervals (a timer that stopped firing, or fired far later, fails it); after kill -9
    the restarted server has all of them."""
    data = tmp_path / "data"
    replay = client(bus_session, namespace)
    proc = start_server(bus_env, data)
    try:
        first = wait_status(replay, lambda s: True, "the replay status")
        interval = first["durability"]["stream_fsync_s"]
        assert interval == 1.0  # the documented default
        _stream_all(replay, "fire")
        synced = wait_status(
            replay,
            lambda s: s["durability"]["unsynced_batches"] == 0,
            "the stream timer's fsync",
            deadline_s=5 * interval,
        )
        assert synced["durability"]["stream_fsyncs"] >= 1
        processes.stop(proc, sig=signal.SIGKILL)
    finally:
        processes.stop(proc)
    with running_server(bus_env, data):
        status = wait_status(replay, lambda s: True, "the restarted server")
        assert status["transitions"] == BATCHES * ROWS
        assert status["recovery"]["transitions"] == BATCHES * ROWS
        for seq in range(BATCHES):
            ack = replay.insert(transition_arrays(ROWS, tag=seq), actor_id="fire", seq=seq)
            assert ack.status == "duplicate", seq
    replay.close()


def test_an_acknowledged_insert_fsyncs_the_streamed_batches_before_it(
    bus_env, bus_session, namespace, tmp_path
):
    """With the timer an hour away, streamed batches wait unsynced (and say so in status); the
    next acknowledged insert's group commit fsyncs them with it."""
    env = dict(bus_env, SEASNAKE_REPLAY_STREAM_FSYNC_S="3600")
    replay = client(bus_session, namespace)
    with running_server(env, tmp_path / "data"):
        wait_status(replay, lambda s: True, "the replay status")
        written = _stream_all(replay, "fire")
        assert written["durability"]["unsynced_batches"] == BATCHES
        assert written["durability"]["stream_fsyncs"] == 0
        fsyncs = written["durability"]["fsyncs"]
        ack = replay.insert(transition_arrays(ROWS, tag=99), actor_id="acked", seq=0, env_id="e7")
        assert ack.status == "stored"
        after = replay.status()
        assert after is not None
        assert after["durability"]["unsynced_batches"] == 0
        assert after["durability"]["fsyncs"] == fsyncs + 1  # one group commit for all of them
        assert after["durability"]["stream_fsyncs"] == 0
    replay.close()

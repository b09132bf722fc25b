"""Issue 25's attacks by *insiders*: holders of the guest credentials a default ``seasnake up``
writes, against a real secure session (``seasnake up -p cartpole``, as
``test_security_attacks.py``).

Each attack is valid at the bus level (the guest's own keys, frames that decode), so the ACL lets
it through; what must hold is in the services: the learner serves each identity fairly and
bounds what a packet may claim, the replay server bounds what one identity may store, the run
directory is private. The figures measured here are printed (``-s``) and quoted in
docs/security.md; the assertions bound counts and shares, not seconds.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
import zenoh
from insider_helpers import (
    BLOCK,
    HONEST,
    Session,
    applied,
    by_id,
    gradient,
    push_gradients,
    up_session,
)
from processes import wait_until
from session_helpers import processes_with_env

from seasnake.common.bus import query_bytes, query_json
from seasnake.common.codec import decode, encode
from seasnake.common.messages.replay import InsertAck, TransitionBatch
from seasnake.common.private_files import loose_files
from seasnake.services.replay.storage import SEGMENT_DIR

pytestmark = pytest.mark.timeout(900)  # real processes on a busy 2-core machine

IDENTITY_BYTES = 48 * 1024 * 1024  # the replay's per-identity budget in this session
SEGMENT_BYTES = 4 * 1024 * 1024


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Iterator[Session]:
    run = tmp_path_factory.mktemp("insiders")
    output = tmp_path_factory.mktemp("insiders-out") / "up.out"  # the test's file, not the run's
    env = {
        "SEASNAKE_REPLAY_IDENTITY_BYTES": str(IDENTITY_BYTES),
        "SEASNAKE_REPLAY_SEGMENT_BYTES": str(SEGMENT_BYTES),
        # what the learner does with every frame of a flood (and the 4 poisoned packets sent
        # back to back): the router's rate limit, which drops most, is test_security_rate_limit
        "SEASNAKE_ROUTER_MAX_GRADIENT_RATE": "0",
    }
    running = up_session(run, output, env)
    try:
        yield running
    finally:
        running.close()


def test_poisoned_counters_are_rejected(session: Session) -> None:
    """env_steps = 10**18, returns of 1e300, more episodes than steps: rejected, counted
    nowhere; status env_steps stays the sum of what the actors' applied packets carried."""
    before = session.status()
    n = before["num_params"]
    zero = np.zeros(n, np.float32)
    hostile = session.open_as("guest-2")
    try:
        version = before["version"]
        poisoned = [
            dict(env_steps=10**18, episodes=1, episode_returns=[10.0]),
            dict(env_steps=20, episodes=1, episode_returns=[1e300]),
            dict(env_steps=3, episodes=50, episode_returns=[]),
            dict(env_steps=20, episodes=2, episode_returns=[1.0] * 500),
        ]
        for seq, fields in enumerate(poisoned):
            frame = gradient("guest-2", 10_000 + seq, version, zero, **fields)
            hostile.put(session.keys.learner_gradients_from("guest-2"), frame, **BLOCK)
        session.barrier(hostile)
    finally:
        hostile.close()
    expected = before["gradients"]["rejected"].get("implausible_counters", 0) + len(poisoned)
    after = wait_until(
        lambda: (s := session.status())["gradients"]["rejected"].get("implausible_counters", 0)
        >= expected and s,
        60, interval_s=0.3, what="the poisoned packets counted",
    )  # fmt: skip
    assert after["gradients"]["rejected"]["implausible_counters"] == expected
    actors = by_id(after)
    assert after["env_steps"] == sum(a["env_steps"] for a in after["actors"])  # the true count
    assert after["env_steps"] < 10**9
    assert actors.get("guest-2", {}).get("env_steps", 0) == 0
    assert after["mean_episode_return"] is None or after["mean_episode_return"] <= 500
    # the checkpoint written after the attack carries the same counters (weights_only load)
    poisoned_at = time.time()
    path = wait_until(
        lambda: (c := session.status()["checkpoint"])["time"] and c["time"] > poisoned_at
        and Path(c["path"]),
        240, interval_s=1.0, what="a checkpoint after the poisoned packets",
    )  # fmt: skip
    payload = torch.load(path, weights_only=True)
    assert payload["counters"]["env_steps"] < 10**9
    assert payload["counters"]["env_steps"] >= after["env_steps"]


def test_a_malicious_guest_gets_at_most_its_fair_share(session: Session) -> None:
    """guest-2 pushes gradients of norm 39 (under the clip of 40) at 60/s for 30 s: its share of
    the applied updates stays at most a fair 1/3 (plus one frame per window)."""
    before = session.status()
    sent: list[int] = []
    seconds = 30.0
    push_gradients(session, "guest-2", time.monotonic() + seconds, 60.0, 39.0, sent)
    after = session.status()
    base, now = applied(before), applied(after)
    delta = {k: now[k] - base.get(k, 0) for k in now}
    total = after["updates"] - before["updates"]
    guest = delta.get("guest-2", 0)
    share = guest / total if total else 0.0
    recent = by_id(after)["guest-2"]["recent_share"]
    print(
        f"\nmalicious guest: sent {sent[0]} in {seconds:.0f} s, applied {guest} of {total} "
        f"({share:.1%}); honest {[delta.get(a, 0) for a in HONEST]}; recent_share {recent}; "
        f"throttled {after['gradients']['throttled']}; load {os.getloadavg()[0]:.2f}"
    )
    assert sent[0] >= 1000
    assert all(delta.get(a, 0) > 0 for a in HONEST)
    # fair share among 3 active senders: picked only while g < (g + h) / 3 + slack (2) in a
    # 10-s window, so g < h / 2 + 3 per window (h: the honest gradients applied; stale frames
    # are refunded): a share of 1/3 plus a few frames
    stale = after["gradients"]["rejected"].get("stale", 0) - before["gradients"]["rejected"].get(
        "stale", 0
    )
    assert guest <= (total - guest + stale) / 2 + 3 * (seconds / 10 + 2), (guest, total)


def test_a_two_guest_flood_leaves_the_honest_actors_their_updates(session: Session) -> None:
    """guest-1 and guest-2 push zero gradients as fast as they can for 20 s: each gets at most
    its fair share of the updates, the honest actors lose no frame and keep being applied, and
    status answers within 2 s (at least 90 % of the queries on a loaded machine)."""
    seconds = 20.0
    before = session.status()
    time_before = time.monotonic()
    wait_until(lambda: time.monotonic() - time_before >= seconds, seconds + 5, interval_s=0.5)
    quiet = session.status()
    honest_quiet = sum(applied(quiet)[a] - applied(before)[a] for a in HONEST)
    asked, answered = [0], [0]
    stop_at = time.monotonic() + seconds
    sent: list[int] = []
    floods = [
        threading.Thread(target=push_gradients, args=(session, g, stop_at, None, 0.0, sent))
        for g in ("guest-1", "guest-2")
    ]
    for thread in floods:
        thread.start()
    while time.monotonic() < stop_at:
        asked[0] += 1
        answered[0] += query_json(session.reader, session.keys.learner_status, 2.0) is not None
        asked[0] += 1
        answered[0] += query_json(session.reader, session.keys.replay_status, 2.0) is not None
    for thread in floods:
        thread.join(timeout=60)
    flooded = session.status()
    honest_flooded = sum(applied(flooded)[a] - applied(quiet)[a] for a in HONEST)
    kept = honest_flooded / honest_quiet if honest_quiet else 0.0
    rejected = flooded["gradients"]["rejected"]
    print(
        f"\nflood: sent {sum(sent)} frames in {seconds:.0f} s; honest applied {honest_flooded} vs "
        f"{honest_quiet} unflooded ({kept:.0%}); status answered {answered[0]}/{asked[0]}; "
        f"queue_full {rejected.get('queue_full', 0)}; load {os.getloadavg()[0]:.2f}"
    )
    assert sum(sent) >= 2000
    assert answered[0] >= 0.9 * asked[0]
    # each guest held to its fair share: picked only while g < (g + others) / active + slack
    # (2) in a 10-s window, active >= 3, so g < others / 2 + 3 per window. The honest actors'
    # rate itself is a timing: bench/bench_insiders.py flood measures it on a quiet machine.
    total = flooded["updates"] - quiet["updates"]
    stale = rejected.get("stale", 0) - quiet["gradients"]["rejected"].get("stale", 0)
    windows = seconds / 10 + 2
    for guest in ("guest-1", "guest-2"):
        mine = applied(flooded).get(guest, 0) - applied(quiet).get(guest, 0)
        assert mine <= (total - mine + stale) / 2 + 3 * windows, (guest, mine, total)
    assert honest_flooded > 0
    actors = by_id(flooded)
    assert all(actors[a]["dropped"] == 0 for a in HONEST)


def _transitions(actor: str, seq: int, env_id: str, obs: np.ndarray, reward: float) -> bytes:
    b = obs.shape[0]
    arrays = {
        "obs": obs, "next_obs": obs, "action": np.zeros(b, np.int64),
        "reward": np.full(b, reward, np.float32), "terminated": np.zeros(b, bool),
        "truncated": np.zeros(b, bool),
    }  # fmt: skip
    return encode(TransitionBatch(actor_id=actor, seq=seq, env_id=env_id), arrays)


def _insert(bus: zenoh.Session, session: Session, frame: bytes, who: str) -> InsertAck:
    replies = query_bytes(bus, session.keys.replay_insert_from(who), frame, timeout=60.0)
    assert len(replies) == 1
    return decode(replies[0], InsertAck)[0]


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for {pid}")


def test_a_table_flood_stays_in_the_identity_budget(session: Session) -> None:
    """guest-2 inserts obs of 4,096 numbers into 15 new env ids, then rewards of 3e38 and
    observations of 3e38 into the session's own table: 2 tables made, its bytes under the
    budget, segments under segment_bytes, and recovery after kill -9 reads back only that."""
    replay = session.replay()
    pid = replay["pid"]
    rss_before = _rss_mb(pid)
    hostile = session.open_as("guest-2")
    acks: list[InsertAck] = []
    obs = np.ones((64, 4096), np.float32)  # 2 MiB of arrays a batch (obs and next_obs)
    try:
        seq = 0
        for table in range(15):
            for _ in range(16 if table < 2 else 1):
                acks.append(_insert(hostile, session, _transitions(
                    "guest-2", seq, f"flood-{table}", obs, 1.0), "guest-2"))  # fmt: skip
                seq += 1
        huge = np.zeros((4, 4), np.float32)
        huge[:, 1] = 3e38  # cart velocity: an unbounded dimension of CartPole
        frames = [
            _transitions("guest-2", seq, "CartPole-v1", huge, 0.0),
            _transitions("guest-2", seq + 1, "CartPole-v1", np.zeros((4, 4), np.float32), 3e38),
        ]
        bounded = [_insert(hostile, session, frame, "guest-2") for frame in frames]
    finally:
        hostile.close()
    status = session.replay()
    stored = [a for a in acks if a.status == "stored"]
    reasons = {a.reason for a in acks if a.status != "stored"}
    flood_tables = [name for name in status["tables"] if name.startswith("flood-")]
    used = status["quotas"]["identity_bytes"]["bytes"].get("guest-2", 0)
    segments = sorted((Path(status["data_dir"]) / SEGMENT_DIR).glob("*.mcap"))
    biggest = max(p.stat().st_size for p in segments)
    rss_after = _rss_mb(pid)
    print(
        f"\ntable flood: {len(stored)} of {len(acks)} batches stored, tables {flood_tables}, "
        f"guest bytes {used / 2**20:.1f} MiB (budget {IDENTITY_BYTES / 2**20:.0f}), replay RSS "
        f"{rss_before:.0f} -> {rss_after:.0f} MB, biggest segment {biggest / 2**20:.2f} MiB "
        f"(segment_bytes {SEGMENT_BYTES / 2**20:.0f}), reasons {sorted(reasons)}"
    )
    assert len(flood_tables) == 2  # tables_per_identity
    assert reasons == {"over_quota"}
    assert 0 < used <= IDENTITY_BYTES
    assert [(a.status, a.reason) for a in bounded] == [("rejected", "out_of_bounds")] * 2
    assert biggest <= SEGMENT_BYTES + 256 * 1024  # records of ~2.8 MB; the MCAP summary
    assert rss_after - rss_before <= 2 * IDENTITY_BYTES / 2**20 + 100
    # kill -9: the supervisor restarts replay, which reads back what was stored (bounded)
    os.kill(pid, signal.SIGKILL)
    again = wait_until(
        lambda: (s := query_json(session.reader, session.keys.replay_status, 2.0))
        and s["pid"] != pid and s,
        300, interval_s=0.5, what="replay restarted after kill -9",
    )  # fmt: skip
    recovery = again["recovery"]
    print(f"recovery after kill -9: {recovery['seconds']} s; load {os.getloadavg()[0]:.2f}")
    assert again["quotas"]["identity_bytes"]["bytes"].get("guest-2", 0) == used
    assert sorted(n for n in again["tables"] if n.startswith("flood-")) == sorted(flood_tables)


def test_run_files_are_private(session: Session) -> None:
    """Everything under the run directory is 0700 (folders) / 0600 (files): checkpoints, logs,
    settings, replay data, credentials."""
    wait_until(lambda: list(session.run.rglob("learner-*.pt")), 240, what="a checkpoint")
    files = [p for p in session.run.rglob("*") if p.is_file()]
    kinds = {p.suffix for p in files}
    assert {".pt", ".log", ".mcap", ".pem"} <= kinds, kinds
    assert loose_files(session.run) == []
    for path in files:
        assert path.stat().st_mode & 0o777 == 0o600, (path, oct(path.stat().st_mode))


def _router_pid(up_pid: int) -> int | None:
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            with contextlib.suppress(OSError):
                stat = (proc / "stat").read_text().rsplit(")", 1)[1].split()
                argv = (proc / "cmdline").read_bytes().split(b"\0")
                child = any(b"router_child" in arg for arg in argv)
                if int(stat[1]) == up_pid and child and stat[0] != "Z":
                    return int(proc.name)
    return None


def test_the_router_restarts_after_kill_9(session: Session) -> None:
    """The issue: kill -9 of the router ended the session. Now it is a child the launcher
    restarts; the services reconnect on their own (same pids) and training goes on."""
    pids = sorted(processes_with_env("SEASNAKE_NAMESPACE", session.namespace))
    router = wait_until(lambda: _router_pid(session.up.pid), 30, what="the router process")
    os.kill(router, signal.SIGKILL)
    restarted = wait_until(
        lambda: (pid := _router_pid(session.up.pid)) not in (None, router) and pid,
        120, interval_s=0.2, what="the router restarted",
    )  # fmt: skip
    before = wait_until(
        lambda: query_json(session.reader, session.keys.learner_status, 2.0), 180,
        interval_s=0.5, what="status through the new router",
    )  # fmt: skip
    wait_until(
        lambda: (s := query_json(session.reader, session.keys.learner_status, 2.0))
        and s["version"] >= before["version"] + 20,
        240, interval_s=0.5, what="the learner advancing through the new router",
    )  # fmt: skip
    assert session.up.poll() is None
    assert restarted != router
    assert sorted(processes_with_env("SEASNAKE_NAMESPACE", session.namespace)) == pids


def test_every_process_stayed_up(session: Session) -> None:
    assert session.up.poll() is None
    for log in (session.run / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(), log

    def honest_alive() -> dict | None:
        status = session.status()
        alive = {a["id"] for a in status["actors"] if a["alive"]}
        return status if set(HONEST) <= alive else None

    assert wait_until(honest_alive, 60, what="the honest actors alive")["version"] > 0
    assert len(processes_with_env("SEASNAKE_NAMESPACE", session.namespace)) == 4

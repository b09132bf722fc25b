"""The fault suite: a live CartPole session (router, learner, replay, an env actor) survives, one
after the other, kill -9 of the learner, of the replay server and of the router, and a 10-s
network cut between the actor and the router (a veth pair between two network namespaces, the
link taken down). Each fault asserts recovery and prints its figures as a ``FAULT {...}`` line
(time to recover, updates lost, transitions lost, inserts re-sent), the figures of
``docs/reliability.md``; with ``SEASNAKE_FAULT_FIGURES=path`` they are also appended there.

Killed services are restarted by the test itself at once (in ``seasnake up`` the launcher does
this); the router's clients are never restarted: they must reconnect on their own.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import free_port
from netns import VethPair, veth_pair
from processes import REPO, start, stop, wait_until
from replay_helpers import transition_arrays

from seasnake.common.bus import open_session, query_bytes, query_json
from seasnake.common.bus_settings import BusSettings
from seasnake.common.codec import decode, encode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket, WeightsMessage
from seasnake.services.replay.client import ReplayClient, ReplayUnavailable

ROUTER_SCRIPT = """
import signal, sys, threading
from seasnake.common.bus import start_router
router = start_router(sys.argv[1:])
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *_: stop.set())
print("router up", flush=True)
while not stop.wait(0.5):
    pass
router.close()
"""
CUT_S = 10.0


def report(name: str, **figures) -> dict:
    line = {"fault": name, **figures}
    print("FAULT " + json.dumps(line), flush=True)
    path = os.environ.get("SEASNAKE_FAULT_FIGURES")
    if path:
        with open(path, "a") as out:
            out.write(json.dumps(line) + "\n")
    return line


class AckedWriter:
    """Acknowledged inserts in a loop, as an actor that must lose nothing does them: a batch is
    re-sent (same seq) until the server acknowledges it as stored or duplicate."""

    def __init__(self, session, keys: Keys) -> None:
        self.client = ReplayClient(session, keys, timeout=2.0)
        self.acked: dict[int, str] = {}
        self.resent = 0
        self.seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ack = self.client.insert(
                    transition_arrays(16, obs_dim=4, tag=self.seq), actor_id="acked", seq=self.seq
                )
            except (ReplayUnavailable, TimeoutError, ValueError):
                self.resent += 1
                self._stop.wait(0.2)
                continue
            assert ack.status in ("stored", "duplicate"), ack
            self.acked[self.seq] = ack.status
            self.seq += 1
            self._stop.wait(0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=30)


class Session:
    """The processes of the faulted session and bus views of them."""

    def __init__(self, tmp: Path, net: VethPair) -> None:
        self.tmp = tmp
        self.net = net
        self.namespace = f"f{uuid.uuid4().hex[:8]}"
        self.keys = Keys(self.namespace)
        self.port = free_port()
        self.socket = f"/tmp/secr-{uuid.uuid4().hex[:8]}.sock"
        self.local = f"unixsock-stream/{self.socket}"
        self.remote = f"tcp/{net.router_ip}:{self.port}"
        self.env = {
            **os.environ,
            "SEASNAKE_NAMESPACE": self.namespace,
            "SEASNAKE_ZENOH_CONNECT": self.local,
        }
        self.procs: dict[str, subprocess.Popen] = {}
        self.outputs: dict[str, list[str]] = {}

    def start_router(self) -> None:
        Path(self.socket).unlink(missing_ok=True)
        self.procs["router"] = subprocess.Popen(
            [*self.net.exec_prefix(self.net.router_ns), sys.executable, "-c", ROUTER_SCRIPT,
             self.remote, self.local],
            cwd=REPO, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip
        wait_until(lambda: Path(self.socket).exists(), 30, what="the router's socket")

    def start_learner(self) -> None:
        self.procs["learner"] = start(
            ["-m", "seasnake.services.learner", "--checkpoint-dir", str(self.tmp / "ck"),
             "--checkpoint-every-updates", "25", "--checkpoint-every-s", "0",
             "--env", "CartPole-v1"],
            env=self.env,
        )  # fmt: skip

    def start_replay(self) -> None:
        self.procs["replay"] = start(
            ["-m", "seasnake.services.replay", "--data-dir", str(self.tmp / "replay")],
            env=self.env,
        )

    def start_actor(self) -> None:
        self.procs["actor"] = subprocess.Popen(
            [*self.net.exec_prefix(self.net.actor_ns), sys.executable, "-m", "seasnake.cli.app",
             "actor", "env", "--env", "CartPole-v1", "--n-steps", "32", "--connect", self.remote,
             "--namespace", self.namespace, "--actor-id", "remote"],
            cwd=REPO, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip

    def kill(self, name: str) -> float:
        proc = self.procs[name]
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=30)
        self.outputs.setdefault(name, []).append(out.decode(errors="replace"))
        assert proc.returncode == -signal.SIGKILL
        return time.monotonic()

    def learner(self, session) -> dict | None:
        return query_json(session, self.keys.learner_status, 1.0)

    def replay(self, session) -> dict | None:
        return query_json(session, self.keys.replay_status, 1.0)

    def alive(self, *names: str) -> None:
        for name in names:
            assert self.procs[name].poll() is None, (name, stop(self.procs[name])[-3000:])


def _remote(status: dict | None) -> dict:
    for actor in (status or {}).get("actors", []):
        if actor["id"] == "remote":
            return actor
    return {}


def _advanced(s: Session, bus, version: int, stored: int, what: str, deadline: float = 180):
    """Wait until the learner is past ``version`` and replay stored more than ``stored``."""

    def check():
        learner, replay = s.learner(bus), s.replay(bus)
        if learner and replay and learner["version"] > version:
            return (learner, replay) if replay["transitions_stored"] > stored else None
        return None

    return wait_until(check, deadline, interval_s=0.2, what=what)


@pytest.fixture
def faulted(tmp_path: Path):
    with veth_pair() as net:
        s = Session(tmp_path, net)
        try:
            s.start_router()
            s.start_learner()
            s.start_replay()
            with open_session(BusSettings(zenoh_connect=[s.local], namespace=s.namespace)) as bus:
                wait_until(lambda: s.learner(bus), 120, what="the learner")
                wait_until(lambda: s.replay(bus), 120, what="replay")
                s.start_actor()
                yield s, bus
        finally:
            for name, proc in s.procs.items():
                s.outputs.setdefault(name, []).append(stop(proc, timeout=60))
            Path(s.socket).unlink(missing_ok=True)
            for name, outputs in s.outputs.items():  # shown by pytest when the test fails
                print(f"--- {name} ---\n" + "\n".join(o[-2500:] for o in outputs))


@pytest.mark.timeout(900)  # a loaded machine: slower, never a different outcome
def test_the_session_survives_kill_9_of_learner_replay_router_and_a_network_cut(faulted):
    s, bus = faulted
    writer = AckedWriter(bus, s.keys)
    try:
        learner, _replay = _advanced(s, bus, 30, 0, "the session training and storing")
        assert _remote(learner).get("alive"), learner["actors"]

        # --- kill -9 of the learner, restarted at once: it resumes from its checkpoint
        before = s.learner(bus)
        killed = s.kill("learner")
        s.start_learner()
        resumed = wait_until(lambda: s.learner(bus), 120, what="the restarted learner")
        assert resumed["resumed_from"], resumed
        learner, _ = _advanced(s, bus, resumed["version"], 0, "updates after the restart")
        recovered = time.monotonic()
        report(
            "kill -9 learner",
            recover_s=round(recovered - killed, 1),
            version_before=before["version"],
            resumed_version=resumed["version"],
            updates_lost=before["version"] - resumed["version"],
        )
        assert 0 <= before["version"] - resumed["version"] <= 25 + 10  # one checkpoint interval

        # --- kill -9 of replay, restarted: the streamed tail is recovered, acks are honoured
        wait_until(lambda: len(writer.acked) >= 5, 120, what="acknowledged inserts")
        before = s.replay(bus)
        acked_before, resent_before = len(writer.acked), writer.resent
        killed = s.kill("replay")
        s.start_replay()
        restarted = wait_until(lambda: s.replay(bus), 120, what="the restarted replay")
        _advanced(s, bus, -1, restarted["transitions_stored"], "transitions after the restart")
        wait_until(lambda: len(writer.acked) > acked_before + 3, 120, what="acks again")
        recovered = time.monotonic()
        kept = restarted["recovery"]["transitions"]
        report(
            "kill -9 replay",
            recover_s=round(recovered - killed, 1),
            transitions_before=before["transitions"],
            transitions_recovered=kept,
            transitions_lost=max(0, before["transitions"] - kept),
            inserts_resent=writer.resent - resent_before,
            acked_inserts=acked_before,
        )
        assert kept >= before["transitions"]  # everything the last status showed came back
        # every acknowledged batch is on disk: sent again, each is a duplicate
        probe = ReplayClient(bus, s.keys, timeout=10.0)
        for seq in range(acked_before):
            arrays = transition_arrays(16, obs_dim=4, tag=seq)
            assert probe.insert(arrays, actor_id="acked", seq=seq).status == "duplicate", seq

        # --- kill -9 of the router, restarted on the same endpoints: clients reconnect alone
        pids = {name: s.procs[name].pid for name in ("learner", "replay", "actor")}
        before_l, before_r = s.learner(bus), s.replay(bus)
        killed = s.kill("router")
        s.start_router()
        _advanced(
            s, bus, before_l["version"], before_r["transitions_stored"],
            "training and storing through the new router", deadline=120,
        )  # fmt: skip
        wait_until(lambda: _remote(s.learner(bus)).get("alive"), 120, what="the actor back")
        recovered = time.monotonic()
        s.alive("learner", "replay", "actor")
        assert {name: s.procs[name].pid for name in pids} == pids  # nobody was restarted
        report("kill -9 router", recover_s=round(recovered - killed, 1), restarts=0)

        # --- 10 s without a network between the actor and the router
        before = _remote(s.learner(bus))
        cut_at = time.monotonic()
        s.net.cut()
        time.sleep(CUT_S)  # the fault's length, not a wait for a condition
        during = _remote(s.learner(bus))
        s.net.restore()
        restored = time.monotonic()
        s.alive("actor")
        after = wait_until(
            lambda: (r := _remote(s.learner(bus))) and r.get("alive")
            and r.get("applied", 0) > during.get("applied", 0) and r,
            120, interval_s=0.2, what="the actor's gradients applied after the cut",
        )  # fmt: skip
        recovered = time.monotonic()
        report(
            "network cut 10 s (actor-router)",
            cut_s=round(restored - cut_at, 1),
            recover_after_restore_s=round(recovered - restored, 1),
            applied_before=before.get("applied"),
            applied_during_cut=during.get("applied", 0) - before.get("applied", 0),
            applied_after=after.get("applied"),
        )
        s.alive("learner", "replay", "actor", "router")
    finally:
        writer.close()
    # the actor's own figures: gradients it dropped while no learner was reachable
    out = stop(s.procs["actor"], timeout=60)
    counters = [json.loads(line) for line in out.splitlines() if line.startswith('{"env_steps"')]
    assert counters, out[-3000:]
    report(
        "actor counters",
        pushed=counters[-1]["pushed"],
        dropped_gradients=counters[-1]["dropped"],
        transitions_sent=counters[-1]["transitions"],
    )


def test_a_gradient_flood_keeps_the_learner_inbox_bounded(
    bus_env, bus_session, bus_settings, tmp_path: Path
) -> None:
    """2,000 valid gradients as fast as one client can put them, into an inbox of 8: the
    inbox never holds more than 8, and every frame is accounted for (applied or rejected with
    a reason, ``queue_full`` among them); the learner stays up and answers throughout."""
    keys = Keys(bus_settings.namespace)
    learner = start(
        ["-m", "seasnake.services.learner", "--env", "CartPole-v1", "--queue-size", "8",
         "--checkpoint-dir", str(tmp_path / "ck")],
        env=bus_env,
    )  # fmt: skip
    sent, peak = 2000, [0]
    try:
        first = wait_until(
            lambda: query_json(bus_session, keys.learner_status, 1.0), 120, what="the learner"
        )
        assert first["gradients"]["queue_size"] == 8
        _, arrays = decode(query_bytes(bus_session, keys.learner_weights)[0], WeightsMessage)
        size = arrays["params"].size
        grad = np.full(size, 1e-4, np.float32)
        done = threading.Event()

        def watch() -> None:
            while not done.is_set():
                status = query_json(bus_session, keys.learner_status, 2.0)
                if status:
                    peak[0] = max(peak[0], status["gradients"]["queued"])

        watcher = threading.Thread(target=watch)
        watcher.start()
        block = {"congestion_control": zenoh.CongestionControl.BLOCK}
        for seq in range(sent):
            packet = GradientPacket(actor_id="flood", seq=seq, weights_version=0)
            bus_session.put(
                keys.learner_gradients_from("flood"), encode(packet, {"grad": grad}), **block
            )
        final = wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 2.0))
            and s["gradients"]["received"] == sent and s["gradients"]["queued"] == 0 and s,
            120, what="every flooded gradient accounted for",
        )  # fmt: skip
        done.set()
        watcher.join(timeout=30)
        grads = final["gradients"]
        assert grads["applied"] + grads["rejected_total"] == sent, grads
        assert peak[0] <= grads["queue_size"] == 8, (peak, grads)
        assert learner.poll() is None
        report(
            "gradient flood into an inbox of 8",
            sent=sent,
            applied=grads["applied"],
            rejected=grads["rejected"],
            peak_queued=peak[0],
        )
    finally:
        output = stop(learner, timeout=60)
    assert learner.returncode == 0, output[-3000:]

"""The router's gradient rate limit (issue 25, ``RouterSettings.max_gradient_rate``): Zenoh's
ingress downsampling, one rule per actor identity (``common/access_policy.py``).

First on real routers in this process (a host's router joined to the learner's, as in
``deploy/multi-host.md``), then against a real secure ``seasnake up -p cartpole`` session whose
router child takes the rate from ``SEASNAKE_ROUTER_MAX_GRADIENT_RATE``: a guest flooding its
own gradient key as fast as it can gets at most the rate through to the learner, and the
learner's seq-gap counter (``missing``) accounts for every frame the router dropped.

Every bound on what arrives is an upper bound in the time that passed, so a loaded machine (a
slower flood, a later status) can only make it easier to meet.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import free_port
from insider_helpers import BLOCK, DROP, HONEST, Session, Versions, by_id, gradient, up_session
from processes import wait_until

from seasnake.cli.router import router_config as joined_router_config
from seasnake.common.access_policy import gradient_rate_limits
from seasnake.common.bus import open_session, query_bytes, router_config, start_router
from seasnake.common.bus_settings import BusSettings, RouterSettings
from seasnake.common.credentials import Manifest, make_credentials
from seasnake.common.keys import Keys
from seasnake.common.messages import sequence_start

pytestmark = pytest.mark.timeout(900)  # the session test: real processes on a busy machine

NS = "rate"
KEYS = Keys(NS)


def test_one_rule_per_actor_identity_on_its_gradient_key_only(tmp_path: Path) -> None:
    manifest = make_credentials(tmp_path / "c", actors=["actor-1", "guest-1"])
    (limits,) = gradient_rate_limits(manifest, "ns", 250.0)
    assert limits["flows"] == ["ingress"] and limits["messages"] == ["put"]
    assert limits["rules"] == [
        {"key_expr": "seasnake/ns/learner/gradients/actor-1", "freq": 250.0},
        {"key_expr": "seasnake/ns/learner/gradients/guest-1", "freq": 250.0},
    ]  # no replay key, no other role (their ACL lets them write no gradient)
    assert gradient_rate_limits(manifest, "ns", 0.0) == []
    assert gradient_rate_limits(Manifest({"reader": "reader"}), "ns", 250.0) == []
    secure = json.loads(router_config(["tcp/127.0.0.1:1"], tmp_path / "c").get_json("downsampling"))
    assert secure[0]["rules"][0] == {
        "key_expr": "seasnake/*/learner/gradients/actor-1",
        "freq": RouterSettings().max_gradient_rate,
    }
    off = router_config(["tcp/127.0.0.1:1"], tmp_path / "c", max_gradient_rate=0)
    assert json.loads(off.get_json("downsampling")) == []
    assert json.loads(router_config(["tcp/127.0.0.1:1"]).get_json("downsampling")) == []
    assert RouterSettings().max_gradient_rate == 1000.0


class _Counts:
    """Samples received per key."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.keys: Counter[str] = Counter()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.keys[str(sample.key_expr)] += 1

    def get(self, key: str) -> int:
        with self.lock:
            return self.keys[key]


def _barrier(session: zenoh.Session, deadline_s: float) -> None:
    """A get answered by the learner's session on host A: whatever ``session`` put before has
    been routed there (Zenoh keeps each link's order)."""
    wait_until(lambda: query_bytes(session, KEYS.learner_status, timeout=2.0), deadline_s,
               what="a status answer across the two routers")  # fmt: skip


def test_each_identity_has_its_own_budget_on_a_joined_routers_link(tmp_path: Path) -> None:
    """Host B's router carries actor-a and actor-b to host A's router on one link. Each round
    actor-a sends a burst of 5 gradients and 5 replay batches, then, once they are at host A,
    actor-b one gradient: at most one of a's burst passes (5/s), all of its replay batches do,
    and b's gradient is not held by a's budget (with one rule for ``learner/gradients/*`` it
    came milliseconds after a's first and was dropped: b 0 of 6 when tried)."""
    rate, rounds = 5.0, 6
    root = tmp_path / "c"
    make_credentials(root, actors=["actor-a", "actor-b"])
    endpoint_a, endpoint_b = (f"tls/127.0.0.1:{free_port()}" for _ in range(2))
    opened: list[zenoh.Session] = []

    def as_(name: str, endpoint: str) -> zenoh.Session:
        bus = BusSettings(zenoh_connect=[endpoint], namespace=NS, credentials=root / name)
        opened.append(open_session(bus))
        return opened[-1]

    router_a = start_router([endpoint_a], credentials=root, namespace=NS, max_gradient_rate=rate)
    router_b = zenoh.open(joined_router_config([endpoint_b], [endpoint_a], root / "router", rate))
    try:
        learner, replay = as_("learner", endpoint_a), as_("replay", endpoint_a)
        counts = _Counts()
        declared = [
            learner.declare_subscriber(KEYS.learner_gradients, counts),
            replay.declare_subscriber(KEYS.replay_stream, counts),
            learner.declare_queryable(KEYS.learner_status, lambda q: q.reply(q.key_expr, b"{}")),
        ]
        a, b = as_("actor-a", endpoint_b), as_("actor-b", endpoint_b)
        for actor in (a, b):  # B has joined A and knows the learner's keys (the subscribers
            _barrier(actor, 60)  # were declared before the queryable: their declarations first)
        began = time.monotonic()
        for _ in range(rounds):
            for _ in range(5):
                a.put(KEYS.learner_gradients_from("actor-a"), b"g" * 20_000, **BLOCK)
                a.put(KEYS.replay_stream_from("actor-a"), b"r" * 2_000, **BLOCK)
            _barrier(a, 30)  # a's burst has reached host A: the first of it passed just now
            b.put(KEYS.learner_gradients_from("actor-b"), b"g" * 20_000, **BLOCK)
            time.sleep(3 / rate)
        for actor in (a, b):  # everything sent before has been routed to host A
            _barrier(actor, 30)
        took = time.monotonic() - began
        replayed = wait_until(
            lambda: (n := counts.get(KEYS.replay_stream_from("actor-a"))) >= 5 * rounds and n,
            30, what="every replay batch",
        )  # fmt: skip
        got_a = counts.get(KEYS.learner_gradients_from("actor-a"))
        got_b = counts.get(KEYS.learner_gradients_from("actor-b"))
        print(f"\njoined link, {took:.2f} s: actor-a {got_a} of {5 * rounds} gradients, "
              f"actor-b {got_b} of {rounds}, replay {replayed} of {5 * rounds}")  # fmt: skip
        assert replayed == 5 * rounds  # replay keys are never rate limited
        assert 1 <= got_a <= 1 + rate * took  # each identity's frames at most `rate` a second
        # ... on its own budget: b's frames are 3/rate s apart, so (but for a stall of over
        # 2/rate s between two of them) every one passes
        assert got_b > rounds // 2
        for entity in declared:
            entity.undeclare()
    finally:
        for session in reversed(opened):
            session.close()
        router_b.close()
        router_a.close()


# ---------------------------------------------------------------------------------------------
# A real session: `seasnake up -p cartpole` with its router at RATE gradients/s per identity.

RATE = 50.0  # low, for a short test; the honest CartPole actors (10-55/s) may lose some to it


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Iterator[Session]:
    run = tmp_path_factory.mktemp("rate-limited")
    output = tmp_path_factory.mktemp("rate-limited-out") / "up.out"
    env = {RouterSettings.model_config["env_prefix"] + "MAX_GRADIENT_RATE": f"{RATE:g}"}
    running = up_session(run, output, env, min_version=20)
    try:
        yield running
    finally:
        running.close()


def _flood(session: Session, name: str, seconds: float) -> int:
    """``name`` puts zero gradients on its own key as fast as it can (DROP: what its own
    session cannot send is lost too) for ``seconds``; then, once the router has handled them
    (a barrier), one more after more than 1/RATE s, which the router lets through, so the
    learner sees where the flood ended. Returns the number of frames put."""
    bus = session.open_as(name)
    versions = Versions(bus, session.keys)
    key = session.keys.learner_gradients_from(name)
    zero = np.zeros(session.status()["num_params"], np.float32)
    seq = first = sequence_start()
    try:
        wait_until(lambda: versions.version > 0, 120, what=f"{name} seeing weights")
        stop_at = time.monotonic() + seconds
        while time.monotonic() < stop_at:
            bus.put(key, gradient(name, seq, versions.version, zero, env_steps=5), **DROP)
            seq += 1
        session.barrier(bus)
        time.sleep(5 / RATE)
        bus.put(key, gradient(name, seq, versions.version, zero, env_steps=5), **BLOCK)
        seq += 1
        session.barrier(bus)
    finally:
        versions.close()
        bus.close()
    return seq - first


def test_a_flooding_guest_gets_at_most_the_rate_through(session: Session) -> None:
    """guest-1 floods for 8 s: the learner receives at most RATE x the time its link was open
    (+ 2 frames) of its frames and counts the ones between them ``missing``."""
    began = time.monotonic()
    sent = _flood(session, "guest-1", 8.0)
    took = time.monotonic() - began
    bound = RATE * took + 2

    def settled() -> dict | None:  # the guest's frames decoded: none left in the learner's queue
        first = by_id(session.status()).get("guest-1")
        time.sleep(2.0)
        again = by_id(session.status()).get("guest-1")
        keys = ("packets", "dropped", "missing")
        if first and again and all(first[k] == again[k] for k in keys) and again["packets"]:
            return again
        return None

    guest = wait_until(settled, 120, interval_s=0.5, what="the guest's frames decoded")
    received = guest["packets"] + guest["dropped"]  # decoded (applied or rejected) + queue_full
    status = session.status()
    actors = by_id(status)
    honest = [(actors[a]["missing"], actors[a]["packets"]) for a in HONEST]
    print(
        f"\nflood at {RATE:g}/s: sent {sent} in {took:.1f} s, learner received {received} "
        f"(applied {guest['applied']}, rejected {guest['rejected']}, dropped {guest['dropped']}), "
        f"missing {guest['missing']}, renumbered {guest['renumbered']} (bound {bound:.0f}); "
        f"honest (missing, received) {honest}, total missing {status['gradients']['missing']}; "
        f"load {os.getloadavg()[0]:.2f}"
    )
    assert sent > 2 * bound  # a flood: most of it had to be dropped
    assert 1 <= received <= bound
    # the first and the last frame came, so every frame between is received or missing, unless
    # the learner dropped some itself (a full queue: never counted missing) or a gap was over
    # actor_queue (1,024 frames between two that passed: taken as a new numbering, not counted;
    # a flood of 15,000 frames/s had some)
    assert 0 < guest["missing"] <= sent - received
    if guest["dropped"] == 0 and guest["renumbered"] == 0:
        assert received + guest["missing"] == sent
    assert status["gradients"]["missing"] >= guest["missing"]
    assert status["gradients"]["missing"] == sum(a["missing"] for a in status["actors"])

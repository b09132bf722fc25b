"""The learner as a real process behind a real router: it applies exactly the valid packets.

One learner process serves most of this module (starting one costs seconds); each test measures
the change of the counters it causes, so the tests do not depend on each other's order. The
bit-identical Adam check gets a fresh learner of its own, so it always runs from version 0.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import uuid
from collections.abc import Iterator

import numpy as np
import pytest
import torch
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from processes import start, stop, wait_until

from seasnake.common.bus import open_session, query_bytes, query_json
from seasnake.common.bus_settings import BusSettings
from seasnake.common.codec import decode, encode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket, WeightsMessage
from seasnake.common.model import ActorCritic
from seasnake.services.learner.apply import GradientApplier

MAX_STALENESS = 10
MAX_OWN_LAG = 2

# Back-to-back 23 KB puts with the default congestion control (DROP) can be lost in
# transit; a sender that must not lose gradients blocks instead.
BLOCK = {"congestion_control": zenoh.CongestionControl.BLOCK}


@contextlib.contextmanager
def learner_process(zenoh_router: str) -> Iterator[tuple[Keys, zenoh.Session]]:
    """A fresh learner process in its own namespace; yields (keys, session)."""
    namespace = f"t{uuid.uuid4().hex[:10]}"
    env = dict(os.environ, SEASNAKE_ZENOH_CONNECT=zenoh_router, SEASNAKE_NAMESPACE=namespace)
    proc = start(
        ["-m", "seasnake.services.learner", "--max-staleness", str(MAX_STALENESS),
         "--max-own-lag", str(MAX_OWN_LAG), "--seed", "0"],
        env=env,
    )  # fmt: skip
    session = open_session(BusSettings(zenoh_connect=[zenoh_router], namespace=namespace))
    keys = Keys(namespace)
    try:
        wait_until(
            lambda: query_json(session, keys.learner_status, timeout=1.0),
            deadline_s=60,
            what="the learner's status",
        )
        yield keys, session
    finally:
        session.close()
        output = stop(proc)
        assert proc.returncode == 0, output
        assert "Traceback" not in output, output


@pytest.fixture(scope="module")
def learner(zenoh_router: str):
    """The module's shared learner process; yields (keys, session)."""
    with learner_process(zenoh_router) as served:
        yield served


def status(session: zenoh.Session, keys: Keys) -> dict:
    answer = query_json(session, keys.learner_status, timeout=3.0)
    assert answer is not None, "the learner stopped answering"
    return answer


def weights(session: zenoh.Session, keys: Keys) -> tuple[WeightsMessage, np.ndarray]:
    frames = query_bytes(session, keys.learner_weights, timeout=3.0)
    assert frames, "no weights answer"
    header, arrays = decode(frames[0], WeightsMessage)
    return header, arrays["params"].copy()


def wait_received(session: zenoh.Session, keys: Keys, count: int) -> dict:
    """Wait until the learner has received and settled ``count`` packets in total."""

    def settled() -> dict | None:
        doc = status(session, keys)
        g = doc["gradients"]
        done = g["applied"] + g["rejected_total"]
        return doc if g["received"] >= count and done >= count and g["queued"] == 0 else None

    return wait_until(settled, deadline_s=30, what=f"{count} packets settled")


def real_gradient(model: ActorCritic, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """An actor-critic loss gradient on a random batch of window states (a small problem)."""
    obs = torch.as_tensor(rng.standard_normal((32, model.spec.obs_dim)), dtype=torch.float32)
    returns = torch.as_tensor(rng.uniform(0, 1, 32), dtype=torch.float32)
    model.zero_grad()
    dist, value = model(obs)
    actions = dist.sample()
    advantage = (returns - value).detach()
    policy_loss = -(dist.log_prob(actions) * advantage).mean()
    value_loss = 0.5 * (returns - value).pow(2).mean()
    entropy = dist.entropy().mean()
    (policy_loss + value_loss - 0.01 * entropy).backward()
    losses = {
        "policy_loss": policy_loss.item(),
        "value_loss": value_loss.item(),
        "entropy": entropy.item(),
    }
    return model.flat_grads(), losses


def test_real_gradients_advance_the_version_exactly(zenoh_router: str) -> None:
    with learner_process(zenoh_router) as (keys, session):
        _real_gradients_advance_the_version_exactly(keys, session)


def _real_gradients_advance_the_version_exactly(keys: Keys, session: zenoh.Session) -> None:
    header, params = weights(session, keys)
    model = ActorCritic(header.model)
    model.load_flat_params(params)
    before = status(session, keys)
    assert before["version"] == 0 and header.version == 0  # a fresh learner
    rng = np.random.default_rng(1)
    actor = f"real-{uuid.uuid4().hex[:6]}"
    grads = []
    for seq in range(8):
        grad, losses = real_gradient(model, rng)
        grads.append(grad)
        packet = GradientPacket(
            actor_id=actor,
            seq=seq,
            weights_version=header.version,
            env_steps=89,
            episodes=1,
            episode_returns=[float(seq)],
            sent_at=time.time(),
            **losses,
        )
        key = keys.learner_gradients_from(packet.actor_id)
        session.put(key, encode(packet, {"grad": grad}), **BLOCK)
    after = wait_received(session, keys, before["gradients"]["received"] + 8)
    assert after["version"] == before["version"] + 8
    assert after["updates"] == before["updates"] + 8
    assert after["gradients"]["rejected_total"] == before["gradients"]["rejected_total"]
    mine = next(a for a in after["actors"] if a["id"] == actor)
    assert (mine["packets"], mine["env_steps"], mine["episodes"]) == (8, 8 * 89, 8)
    assert mine["mean_return"] == pytest.approx(3.5)
    assert after["losses"]["policy"] is not None and after["latency_ms"]["n"] > 0

    # The same Adam steps in-process, from the same state, give bit-identical weights.
    reference = GradientApplier(header.model, max_staleness=MAX_STALENESS, seed=0)
    assert np.array_equal(reference.params(), params)
    for seq, grad in enumerate(grads):
        reference.apply(GradientPacket(actor_id=actor, seq=seq, weights_version=0), {"grad": grad})
    assert np.array_equal(weights(session, keys)[1], reference.params())


def test_bad_packets_are_counted_and_leave_weights_bit_identical(learner) -> None:
    keys, session = learner
    n = weights(session, keys)[1].size
    # Apply a few first: a pair to repeat, and enough versions and own gradients that a packet
    # on old weights is "stale" (lagging > MAX_STALENESS versions and > MAX_OWN_LAG of its own)
    base = status(session, keys)
    actor = f"bad-{uuid.uuid4().hex[:6]}"
    warmup = max(MAX_OWN_LAG + 1, MAX_STALENESS + 2 - base["version"])
    for seq in range(warmup):
        packet = GradientPacket(actor_id=actor, seq=seq, weights_version=base["version"] + seq)
        session.put(
            keys.learner_gradients_from(actor),
            encode(packet, {"grad": np.full(n, 0.01, np.float32)}),
            **BLOCK,
        )
    before = wait_received(session, keys, base["gradients"]["received"] + warmup)
    version = before["version"]
    header_before, params_before = weights(session, keys)
    assert header_before.version == version

    good = np.zeros(n, np.float32)
    nan = good.copy()
    nan[7] = np.nan

    def packet(seq: int, weights_version: int = version) -> GradientPacket:
        return GradientPacket(actor_id=actor, seq=seq, weights_version=weights_version)

    cases = {
        "non_finite": encode(packet(100), {"grad": nan}),
        "bad_shape": encode(packet(101), {"grad": np.zeros(n - 1, np.float32)}),
        "bad_dtype": encode(packet(102), {"grad": np.zeros(n, np.float64)}),
        "bad_array": encode(packet(103), {"gradient": good}),
        "grad_too_large": encode(packet(104), {"grad": np.full(n, 1e30, np.float32)}),
        "stale": encode(packet(105, weights_version=version - MAX_STALENESS - 1), {"grad": good}),
        "future_version": encode(packet(106, weights_version=version + 1), {"grad": good}),
        "duplicate": encode(packet(0), {"grad": good}),
        "bad_frame": b"definitely not a frame",
        "wrong_type": encode(WeightsMessage(version=1, model=header_before.model), {"p": good}),
        "bad_header": encode(packet(107), {"grad": good}).replace(b'"seq":107', b'"seq":-10'),
    }
    for frame in cases.values():
        session.put(keys.learner_gradients_from(actor), frame, **BLOCK)
    after = wait_received(session, keys, before["gradients"]["received"] + len(cases))

    rejected_before = before["gradients"]["rejected"]
    delta = {
        reason: count - rejected_before.get(reason, 0)
        for reason, count in after["gradients"]["rejected"].items()
    }
    assert {reason: k for reason, k in delta.items() if k} == dict.fromkeys(cases, 1)
    assert after["version"] == version and after["updates"] == before["updates"]
    header_after, params_after = weights(session, keys)
    assert header_after.version == version
    assert params_after.tobytes() == params_before.tobytes()


def test_weights_are_published_on_every_update(learner) -> None:
    keys, session = learner
    received: list[bytes] = []
    subscriber = session.declare_subscriber(
        keys.learner_weights, lambda s: received.append(s.payload.to_bytes())
    )
    header, params = weights(session, keys)
    actor = f"pub-{uuid.uuid4().hex[:6]}"
    sent = []

    def send_until_published() -> bool:
        # The subscription takes a moment to reach the router: keep sending until one lands.
        packet = GradientPacket(actor_id=actor, seq=len(sent), weights_version=header.version)
        key = keys.learner_gradients_from(actor)
        session.put(key, encode(packet, {"grad": np.ones_like(params)}), **BLOCK)
        sent.append(packet)
        return bool(received)

    try:
        wait_until(send_until_published, deadline_s=15, interval_s=0.2, what="a publication")
    finally:
        subscriber.undeclare()
    published, arrays = decode(received[-1], WeightsMessage)
    assert header.version < published.version <= header.version + len(sent)
    assert published.model == header.model
    assert not np.array_equal(arrays["params"], params)


def test_actors_are_tracked_by_liveliness(learner) -> None:
    keys, session = learner
    actor = f"live-{uuid.uuid4().hex[:6]}"

    def record() -> dict | None:
        return next((a for a in status(session, keys)["actors"] if a["id"] == actor), None)

    token = session.liveliness().declare_token(keys.actor_alive(actor))
    try:
        joined = wait_until(lambda: (r := record()) and r["alive"] and r, what="actor alive")
        assert joined["joined_at"] is not None and joined["left_at"] is None
    finally:
        token.undeclare()
    left = wait_until(lambda: (r := record()) and not r["alive"] and r, what="actor gone")
    assert left["left_at"] >= left["joined_at"]


def test_a_plain_zenoh_client_reads_the_status(learner, zenoh_router: str) -> None:
    """No seasnake code on this side: a raw zenoh session and a get on the documented key."""
    keys, _ = learner
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([zenoh_router]))
    config.insert_json5("scouting/multicast/enabled", "false")
    raw = zenoh.open(config)
    try:
        replies = list(raw.get(f"seasnake/{keys.namespace}/learner/status", timeout=3.0))
    finally:
        raw.close()
    assert len(replies) == 1 and replies[0].ok is not None
    doc = json.loads(replies[0].ok.payload.to_bytes())
    assert isinstance(doc["version"], int) and isinstance(doc["updates"], int)
    assert isinstance(doc["actors"], list)
    assert isinstance(doc["gradients"]["rejected"], dict)


def _frames() -> st.SearchStrategy[bytes]:
    """Garbage, mutated valid frames and well-formed packets with hostile contents."""
    n = 5834
    headers = st.builds(
        GradientPacket,
        actor_id=st.text(min_size=1, max_size=20),
        seq=st.integers(0, 2**62),
        weights_version=st.integers(0, 2**62),
        episode_returns=st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
        policy_loss=st.floats(allow_nan=True),
        env_steps=st.integers(0, 10**9),
    )
    arrays = st.one_of(
        st.just(np.zeros(n, np.float32)),
        st.just(np.full(n, np.inf, np.float32)),
        st.integers(0, 10).map(lambda k: np.zeros(k, np.float32)),
        st.just(np.zeros(n, np.int32)),
        st.just(np.zeros((2, n // 2), np.float32)),
    )
    packets = st.builds(lambda h, a: encode(h, {"grad": a}), headers, arrays)

    def mutate(frame: bytes, where: int, byte: int, cut: int) -> bytes:
        where %= len(frame)
        mutated = frame[:where] + bytes([byte]) + frame[where + 1 :]
        return mutated[: len(mutated) - cut % 8]

    mutated = st.builds(
        mutate, packets, st.integers(0, 10**6), st.integers(0, 255), st.integers(0, 100)
    )
    return st.one_of(st.binary(max_size=300), packets, mutated)


def test_random_payloads_never_crash_the_learner(learner) -> None:
    keys, session = learner
    before = status(session, keys)
    sent = []

    @settings(
        max_examples=300,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(_frames())
    def send(frame: bytes) -> None:
        session.put(keys.learner_gradients_from("fuzz"), frame, **BLOCK)
        sent.append(frame)

    send()
    assert len(sent) >= 200
    after = wait_received(session, keys, before["gradients"]["received"] + len(sent))
    assert after["gradients"]["received"] == before["gradients"]["received"] + len(sent)
    settled = after["gradients"]["applied"] + after["gradients"]["rejected_total"]
    assert settled == after["gradients"]["received"]
    assert "internal_error" not in after["gradients"]["rejected"]
    assert "queue_full" not in after["gradients"]["rejected"]
    assert np.isfinite(weights(session, keys)[1]).all()


def test_no_router_is_a_clear_error_not_a_traceback() -> None:
    from conftest import free_port
    from typer.testing import CliRunner

    from seasnake.cli.app import app

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    result = CliRunner().invoke(
        app, ["learner", "--connect-timeout", "0"], env={"SEASNAKE_ZENOH_CONNECT": endpoint}
    )
    assert result.exit_code == 3, result.output
    assert "cannot reach the Zenoh router" in result.output and endpoint in result.output

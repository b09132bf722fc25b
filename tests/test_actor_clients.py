"""The actors' bus clients over a real router: the learner client follows the newest valid
weights, applies its freshness policy and keeps a bounded gradient buffer while no learner
listens, the replay adder bounds what waits for replay, and an env actor waits for an absent
learner and carries on across a learner restart."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest
from processes import start, stop, wait_until

from seasnake.common.bus import query_json
from seasnake.common.codec import decode, encode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket, WeightsMessage
from seasnake.common.messages.replay import TransitionBatch
from seasnake.common.model import ActorCritic, ModelSpec
from seasnake.services.actors.replay_adder import ReplayAdder
from seasnake.services.actors.settings import BusClientSettings
from seasnake.services.learner.client import (
    LearnerClient,
    LearnerClientSettings,
    same_shape_check,
)

SPEC = ModelSpec(obs_dim=4, action_kind="discrete", n_actions=2)


def _weights(version: int, value: float) -> bytes:
    params = np.full(ActorCritic(SPEC).num_params(), value, dtype=np.float32)
    return encode(WeightsMessage(version=version, model=SPEC), {"params": params})


def _client(session, namespace: str, **settings) -> LearnerClient:
    return LearnerClient(
        session, Keys(namespace), "a1", "env", same_shape_check(SPEC),
        LearnerClientSettings(**settings),
    )  # fmt: skip


def test_learner_client_keeps_the_newest_valid_weights(bus_session, namespace: str) -> None:
    keys = Keys(namespace)
    client = _client(bus_session, namespace, backoff_initial_s=0.05, weights_timeout_s=0.3)
    weights = client._weights
    try:
        assert not client.update() and client.model is None and client.version == -1
        assert not weights.fetch()  # no learner: nothing, no error
        client.stop.set()
        assert client.wait_ready() is False  # a stopped wait returns at once
        client.stop.clear()
        with pytest.raises(RuntimeError, match="wait_ready"):
            client.before_gradient()
        bad = np.full(ActorCritic(SPEC).num_params(), np.nan, dtype=np.float32)
        assert not weights.offer(encode(WeightsMessage(version=9, model=SPEC), {"params": bad}))
        assert not weights.offer(b"not a frame")
        for version, value in ((1, 1.0), (3, 3.0), (2, 2.0)):
            weights.offer(_weights(version, value))
        assert client.update() and client.version == 3 and client.spec == SPEC
        assert float(client.model.flat_params()[0]) == 3.0
        assert client.weights_rejected == {"non_finite": 1, "bad_frame": 1}
        bus_session.put(keys.learner_weights, _weights(5, 5.0))  # the subscription path
        wait_until(lambda: client.update() and client.version == 5, 10, what="published weights")
        queryable = bus_session.declare_queryable(
            keys.learner_weights, lambda q: q.reply(keys.learner_weights, _weights(7, 7.0))
        )
        try:
            assert weights.fetch() and client.update() and client.version == 7
        finally:
            queryable.undeclare()
    finally:
        client.close()


def test_weights_that_do_not_fit_their_own_model_are_rejected_not_allocated(
    bus_session, namespace: str
) -> None:
    """A frame whose spec asks for a network of 2**41 parameters (hidden layers of 2**20) but
    carries a few: counted and dropped, so it neither replaces the held weights nor makes the
    actor allocate the network (which used to end the actor with a RuntimeError)."""
    client = _client(bus_session, namespace)
    try:
        assert client._weights.offer(_weights(3, 3.0))
        huge = SPEC.model_copy(update={"actor_hidden": (2**20, 2**20)})
        garbage = encode(
            WeightsMessage(version=99, model=huge), {"params": np.ones(50, dtype=np.float32)}
        )
        assert not client._weights.offer(garbage)
        negative = SPEC.model_copy(update={"critic_hidden": -3})
        params = np.ones(50, dtype=np.float32)
        assert not client._weights.offer(
            encode(WeightsMessage(version=98, model=negative), {"params": params})
        )
        assert client.weights_rejected == {"bad_shape": 1, "bad_model": 1}
        assert client.update() and client.version == 3
        assert client._weights.offer(_weights(4, 4.0))  # the learner's next version still counts
        assert client.update() and client.version == 4 and client.errors == {}
    finally:
        client.close()


def test_a_learner_of_another_network_is_counted_once_and_not_loaded(
    bus_session, namespace: str
) -> None:
    client = _client(bus_session, namespace)
    other = ModelSpec(obs_dim=5, action_kind="discrete", n_actions=2)
    try:
        for version in (1, 1, 2):
            params = np.zeros(ActorCritic(other).num_params(), np.float32)
            message = WeightsMessage(version=version, model=other, learner_id="x")
            client._weights.offer(encode(message, {"params": params}))
            assert not client.update()
        assert client.model is None and client.errors == {"incompatible_model": 2}
    finally:
        client.close()


def test_gradients_wait_in_a_small_buffer_while_no_learner_listens(
    bus_session, namespace: str
) -> None:
    keys = Keys(namespace)
    client = _client(bus_session, namespace, max_pending_gradients=3, max_ahead=None)
    received: list[GradientPacket] = []
    first = client.seq
    try:
        assert not client.learner_present()
        with pytest.raises(RuntimeError, match="wait_ready"):
            client.push(np.zeros(10, np.float32), env_steps=1)
        assert client._weights.offer(_weights(2, 2.0)) and client.update()
        for _ in range(5):
            client.push(np.full(10, 1.0, dtype=np.float32), env_steps=7)
        assert (client.pending, client.dropped, client.sent) == (3, 2, 0)
        sub = bus_session.declare_subscriber(
            keys.learner_gradients, lambda s: received.append(decode(s.payload.to_bytes(),
                                                                     GradientPacket)[0])
        )  # fmt: skip
        try:
            wait_until(client.learner_present, 10, what="matching subscriber")
            assert client.wait_for_learner()  # present: sends what was buffered
            wait_until(lambda: len(received) == 3, 10, what="the buffered packets")
        finally:
            sub.undeclare()
    finally:
        client.close()
    assert [p.seq - first for p in received] == [2, 3, 4]  # the oldest were dropped
    assert all(p.actor_id == "a1" and p.env_steps == 7 for p in received)
    assert all(p.weights_version == 2 for p in received)  # stamped with the copy's version


class FakeLearner:
    """Answers weights gets with ``version`` and counts the gets and the gradients."""

    def __init__(self, session, keys: Keys, version: int) -> None:
        self.version = version
        self.gets = 0
        self.gradients: list[GradientPacket] = []
        self._keys = keys
        self._queryable = session.declare_queryable(keys.learner_weights, self._answer)
        self._subscriber = session.declare_subscriber(
            keys.learner_gradients,
            lambda s: self.gradients.append(decode(s.payload.to_bytes(), GradientPacket)[0]),
        )

    def _answer(self, query) -> None:
        self.gets += 1
        query.reply(self._keys.learner_weights, _weights(self.version, float(self.version)))

    def close(self) -> None:
        self._subscriber.undeclare()
        self._queryable.undeclare()


def test_before_gradient_refreshes_a_slow_rollout_and_asks_when_the_learner_moved_on(
    bus_session, namespace: str
) -> None:
    keys = Keys(namespace)
    learner = FakeLearner(bus_session, keys, version=1)
    client = _client(
        bus_session, namespace, refresh_after_s=0.05, refresh_versions=8, max_ahead=None
    )
    try:
        assert client.wait_ready() and client.version == 1 and learner.gets == 1
        assert client.before_gradient() is client.model and learner.gets == 1  # a fast rollout
        client.stop.wait(0.1)  # a slow rollout, during which the learner published v5
        client._weights.offer(_weights(5, 5.0))
        client.before_gradient()
        assert client.version == 5 and learner.gets == 1  # 4 versions on: no get needed
        wait_until(client.learner_present, 10, what="the fake learner's subscriber")
        client.push(np.zeros(10, np.float32), env_steps=1)  # stamped v5; a new rollout begins
        client._weights.offer(_weights(20, 20.0))  # the learner moves 15 versions on ...
        learner.version = 30  # ... and is further still than its last published frame
        client.stop.wait(0.1)
        client.before_gradient()
        assert learner.gets == 2 and client.version == 30
        wait_until(lambda: learner.gradients, 10, what="the pushed gradient")
        assert learner.gradients[0].weights_version == 5
    finally:
        client.close()
        learner.close()


def test_flow_control_waits_for_newer_weights_after_max_ahead_gradients(
    bus_session, namespace: str
) -> None:
    """Two gradients on one version, and no newer weights published: the client waits
    ``sync_timeout_s`` and then asks the learner, so its third gradient is on the new version."""
    keys = Keys(namespace)
    learner = FakeLearner(bus_session, keys, version=3)
    client = _client(bus_session, namespace, max_ahead=2, sync_timeout_s=0.2)
    try:
        assert client.wait_ready() and client.version == 3
        wait_until(client.learner_present, 10, what="the fake learner's subscriber")
        gets = learner.gets
        client.push(np.zeros(10, np.float32), env_steps=1)
        assert learner.gets == gets and client.version == 3  # one ahead: no wait
        learner.version = 4
        client.push(np.zeros(10, np.float32), env_steps=1)
        assert learner.gets == gets + 1 and client.version == 4
        client.push(np.zeros(10, np.float32), env_steps=1)
        wait_until(lambda: len(learner.gradients) == 3, 10, what="three gradients")
        assert [g.weights_version for g in learner.gradients] == [3, 3, 4]
    finally:
        client.close()
        learner.close()


def test_replay_adder_batches_and_bounds_what_waits_for_replay(bus_session, namespace: str) -> None:
    keys = Keys(namespace)
    adder = ReplayAdder(
        bus_session, keys, "a1", "env", "CartPole-v1",
        BusClientSettings(transition_batch=4, max_pending_batches=2),
    )  # fmt: skip
    frames: list[bytes] = []
    first = adder.seq
    try:
        for i in range(13):  # 3 full batches (one dropped) + 1 transition still open
            adder.add(np.full(4, i), i % 2, 1.0, np.full(4, i + 1), i == 12, False)
        assert (adder.sent_batches, adder.dropped_batches) == (0, 1)
        sub = bus_session.declare_subscriber(
            keys.replay_stream, lambda s: frames.append(s.payload.to_bytes())
        )
        try:
            wait_until(adder.replay_present, 10, what="matching subscriber")
            adder.close()
            wait_until(lambda: len(frames) == 3, 10, what="the pending batches")
        finally:
            sub.undeclare()
    finally:
        if adder.sent_batches == 0:
            adder.close()
    decoded = [decode(frame, TransitionBatch) for frame in frames]
    assert [header.seq - first for header, _ in decoded] == [1, 2, 3]
    _, arrays = decoded[-1]
    assert arrays["obs"].shape == (1, 4) and bool(arrays["terminated"][0])
    _, arrays = decoded[0]
    assert arrays["obs"].dtype == np.float32 and arrays["action"].dtype == np.int64
    np.testing.assert_array_equal(arrays["obs"][:, 0], [4, 5, 6, 7])
    assert adder.sent_transitions == 9


def test_env_actor_waits_for_the_learner_and_survives_its_restart(
    tmp_path: Path, bus_env: dict[str, str], bus_session, namespace: str
) -> None:
    keys = Keys(namespace)
    learner_args = ["-m", "seasnake.cli.app", "learner", "--env", "CartPole-v1", "--lr", "0.001",
                    "--checkpoint-dir", str(tmp_path)]  # fmt: skip
    actor = start(
        ["-m", "seasnake.services.actors", "env", "--env", "CartPole-v1", "--actor-id", "patient"],
        env=bus_env,
    )
    learner = None
    try:
        wait_until(
            lambda: list(bus_session.liveliness().get(keys.actor_alive("patient"), timeout=0.5)),
            60, what="the actor's liveliness token",
        )  # fmt: skip
        assert actor.poll() is None  # no learner yet: it waits, it does not crash
        learner = start(learner_args, env=bus_env)
        first = wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 1.0))
            and s["version"] >= 20 and s,
            60, interval_s=0.3, what="the waiting actor's gradients applied",
        )  # fmt: skip
        assert stop(learner) is not None and learner.returncode == 0
        assert actor.poll() is None  # the learner left: the actor waits again
        learner = start(learner_args, env=bus_env)
        wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 1.0))
            and s["version"] >= first["version"] + 20,
            60, interval_s=0.3, what="learning to resume after the learner's restart",
        )  # fmt: skip
        assert actor.poll() is None
    finally:
        output = stop(actor)
        if learner is not None:
            stop(learner)
    assert actor.returncode == 0, output
    counters = json.loads([line for line in output.splitlines() if line.startswith("{")][-1])
    assert counters["gradients"] > 40 and counters["env_steps"] > 0


@pytest.mark.parametrize(
    ("env_id", "learner_env"),
    [("Pendulum-v1", ["--env", "Pendulum-v1"]), ("seasnake/SnakeWindows-v0", [])],
    ids=["continuous", "window-rows"],
)
def test_env_actor_trains_continuous_and_row_policies(
    env_id: str, learner_env: list[str], bus_env: dict[str, str], bus_session, namespace: str
) -> None:
    """Continuous actions (Gaussian policy) and the snake's 6 rows sharing the window policy."""
    keys = Keys(namespace)
    learner = start(["-m", "seasnake.cli.app", "learner", *learner_env], env=bus_env)
    actor = None
    try:
        wait_until(lambda: query_json(bus_session, keys.learner_status, 1.0), 60, what="learner")
        actor = start(
            ["-m", "seasnake.services.actors", "env", "--env", env_id, "--max-steps", "400",
             "--actor-id", "a"],
            env=bus_env,
        )  # fmt: skip
        actor.wait(timeout=120)
        output = stop(actor)
        assert actor.returncode == 0, output
        counters = json.loads([line for line in output.splitlines() if line.startswith("{")][-1])
        assert counters["env_steps"] == 400 and counters["gradients"] >= 2
        status = wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 1.0))
            and s["updates"] >= counters["gradients"] and s,
            30, interval_s=0.2, what="every gradient applied",
        )  # fmt: skip
        assert status["gradients"]["rejected_total"] == 0
    finally:
        if actor is not None:
            stop(actor)
        stop(learner)


def test_learner_client_takes_a_restarted_learners_lower_version(bus_session, namespace) -> None:
    """After kill -9 a learner resumes from an older checkpoint under a new learner_id: its
    lower version must be taken, or every actor would push gradients on a version it lacks."""
    client = _client(bus_session, namespace)

    def frame(version: int, learner_id: str) -> bytes:
        params = np.full(ActorCritic(SPEC).num_params(), version, dtype=np.float32)
        message = WeightsMessage(version=version, model=SPEC, learner_id=learner_id)
        return encode(message, {"params": params})

    try:
        assert client._weights.offer(frame(30, "run-1")) and client.update()
        assert not client._weights.offer(frame(29, "run-1"))  # same run, older: ignored
        assert not client.update() and client.version == 30
        assert client._weights.offer(frame(20, "run-2"))  # restarted run, lower version: taken
        assert client.update() and client.version == 20
        assert float(client.model.flat_params()[0]) == 20.0
    finally:
        client.close()


def test_env_actor_follows_a_learner_killed_and_resumed_from_an_older_checkpoint(
    tmp_path: Path, bus_env: dict[str, str], bus_session, namespace: str
) -> None:
    keys = Keys(namespace)
    learner_args = ["-m", "seasnake.cli.app", "learner", "--env", "CartPole-v1", "--lr", "0.001",
                    "--checkpoint-dir", str(tmp_path), "--checkpoint-every-updates", "10",
                    "--checkpoint-every-s", "0"]  # fmt: skip
    learner = start(learner_args, env=bus_env)
    actor = None
    try:
        wait_until(lambda: query_json(bus_session, keys.learner_status, 1.0), 60, what="learner")
        actor = start(
            [
                "-m",
                "seasnake.services.actors",
                "env",
                "--env",
                "CartPole-v1",
                "--actor-id",
                "follower",
            ],
            env=bus_env,
        )
        wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 1.0))
            and s["version"] >= 25 and s["version"] % 10 != 0 and s,
            60, interval_s=0.05, what="updates past a checkpoint",
        )  # fmt: skip
        stop(learner, sig=signal.SIGKILL)
        learner = start(learner_args, env=bus_env)
        resumed = wait_until(
            lambda: query_json(bus_session, keys.learner_status, 1.0), 60, what="restart"
        )
        wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 1.0))
            and s["version"] >= resumed["version"] + 20,
            60, interval_s=0.3, what="learning to resume on the restarted learner's versions",
        )  # fmt: skip
        assert actor.poll() is None
    finally:
        if actor is not None:
            stop(actor)
        stop(learner)


def test_an_actor_started_before_its_router_waits_for_it(tmp_path: Path, namespace: str) -> None:
    """No router at the endpoint yet: the actor logs the endpoint and retries (it used to end
    with a zenoh.ZError traceback), then joins once a router listens there."""
    from conftest import free_port

    from seasnake.common.bus import open_session, start_router
    from seasnake.common.bus_settings import BusSettings

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "actor.log"
    with log.open("wb") as out:
        actor = start(
            ["-m", "seasnake.services.actors", "env", "--env", "CartPole-v1", "--connect", endpoint,
             "--namespace", namespace, "--actor-id", "early"],
            stdout=out,
        )  # fmt: skip
    router = session = None
    try:
        wait_until(
            lambda: "retrying" in log.read_text() or actor.poll() is not None, 60,
            what="the actor's first retry",
        )  # fmt: skip
        assert actor.poll() is None, log.read_text()
        router = start_router([endpoint])
        session = open_session(BusSettings(zenoh_connect=[endpoint], namespace=namespace))
        token = Keys(namespace).actor_alive("early")
        wait_until(
            lambda: any(r.ok is not None for r in session.liveliness().get(token, timeout=1.0)),
            60, interval_s=0.3, what="the actor's liveliness token",
        )  # fmt: skip
    finally:
        stop(actor)
        if session is not None:
            session.close()
        if router is not None:
            router.close()
    assert actor.returncode == 0, log.read_text()
    assert "Traceback" not in log.read_text()


def test_first_update_after_published_weights_takes_them(bus_session, namespace: str) -> None:
    """Published weights are decoded lazily, when the actor asks: the first update() after they
    arrive must take them (it used to read the generation before the decode, so it reported no
    change and the rollout's gradient went out on the old version)."""
    keys = Keys(namespace)
    client = _client(bus_session, namespace)
    try:
        assert client._weights.offer(_weights(3, 3.0)) and client.update()
        assert client.version == 3
        client._weights.newer.clear()
        bus_session.put(keys.learner_weights, _weights(5, 5.0))
        wait_until(client._weights.newer.is_set, 10, what="the published frame to arrive")
        assert client.update() and client.version == 5
        assert not client.update()  # nothing newer since
    finally:
        client.close()

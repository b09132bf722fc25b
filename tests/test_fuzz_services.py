"""Fuzzing every door of the running services (real processes, real router): hostile frames on
every key the learner, replay, the body and a window worker subscribe to or answer. Property-
based (hypothesis, a bounded number of examples per door, no deadline); afterwards every process
is still up, every hostile frame was counted as a rejection, the learner's weights are
bit-identical (no hostile gradient was applied) and replay stored nothing."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from processes import start, stop, wait_until

from seasnake.common.bus import query_bytes, query_json
from seasnake.common.codec import FRAME_REASONS, decode, encode
from seasnake.common.keys import Keys
from seasnake.common.messages.body import BodyStep, WindowAction
from seasnake.common.messages.learner import GradientPacket, WeightsMessage
from seasnake.common.messages.replay import InsertAck, TransitionBatch, TrialUpload

EXAMPLES = 40
DOOR = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
BLOCK = {"congestion_control": zenoh.CongestionControl.BLOCK}

_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=24,
)


def _raw(header: bytes, body: bytes = b"") -> bytes:
    return b"SSNK\x01" + len(header).to_bytes(4, "little") + header + body


def _envelope(frame_type: str, fields: object, arrays: object = ()) -> bytes:
    header = {"type": frame_type, "version": 1, "fields": fields, "arrays": list(arrays)}
    return _raw(json.dumps(header).encode())


def malformed(frame_type: str) -> st.SearchStrategy[bytes]:
    """Frames no decoder may accept: garbage, deep or huge headers, envelopes without arrays."""
    return st.one_of(
        st.binary(max_size=200),
        st.binary(max_size=200).map(lambda b: b"SSNK\x01" + b),
        st.integers(33, 200_000).map(lambda n: _raw(b"[" * n)),
        st.integers(33, 60_000).map(lambda n: _raw(b'{"type":"x","fields":' + b"[" * n)),
        st.dictionaries(st.text(max_size=12), _json, max_size=6).map(
            lambda f: _envelope(frame_type, f)
        ),
        st.sampled_from([b"NaN", b"1e400", b"-Infinity"]).map(
            lambda t: _raw(b'{"type":"' + frame_type.encode() + b'","version":1,"fields":' + t)
        ),
    )


def _counted(reasons: dict[str, int]) -> int:
    return sum(reasons.values())


# ------------------------------------------------------------------------------ the learner


def _weights(bus_session, keys: Keys):
    return decode(query_bytes(bus_session, keys.learner_weights)[0], WeightsMessage)


def test_fuzz_learner_doors(bus_env, bus_session, namespace: str, tmp_path: Path) -> None:
    keys = Keys(namespace)
    learner = start(
        ["-m", "seasnake.services.learner", "--env", "CartPole-v1", "--checkpoint-dir",
         str(tmp_path / "ck")],
        env=bus_env,
    )  # fmt: skip
    try:
        status = wait_until(
            lambda: query_json(bus_session, keys.learner_status, 1.0), 60, what="the learner"
        )
        weights0, arrays0 = decode(
            query_bytes(bus_session, keys.learner_weights)[0], WeightsMessage
        )
        params0 = arrays0["params"].tobytes()
        size = arrays0["params"].size
        sent = [0]

        def gradient(version: int, grad: np.ndarray, actor: str = "fuzz", seq: int = 0) -> bytes:
            packet = GradientPacket(actor_id=actor, seq=seq, weights_version=version)
            return encode(packet, {"grad": grad})

        wrong_size = (
            st.integers(0, 3 * size)
            .filter(lambda n: n != size)
            .map(lambda n: gradient(0, np.ones(n, np.float32)))
        )
        non_finite = st.tuples(st.integers(0, size - 1), st.sampled_from([np.nan, np.inf])).map(
            lambda t: gradient(0, np.where(np.arange(size) == t[0], t[1], 0.1).astype(np.float32))
        )
        from_the_future = st.integers(1_000, 2**40).map(
            lambda v: gradient(v, np.full(size, 0.01, np.float32))
        )
        huge = st.floats(1e7, 1e30).map(lambda x: gradient(0, np.full(size, x, np.float32)))
        wrong_dtype = st.just(gradient(0, np.zeros(size, np.float64)))
        frames = st.one_of(
            malformed("gradient"), wrong_size, non_finite, from_the_future, huge, wrong_dtype
        )

        @DOOR
        @given(frames)
        def put_gradient(frame: bytes) -> None:
            bus_session.put(keys.learner_gradients_from("fuzz"), frame, **BLOCK)
            sent[0] += 1

        put_gradient()

        @DOOR
        @given(st.binary(max_size=300) | malformed("status"))
        def ask(payload: bytes) -> None:
            for key in (keys.learner_status, keys.learner_weights):
                assert query_bytes(bus_session, key, payload, timeout=10.0), key

        ask()
        final = wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 2.0))
            and s["gradients"]["received"] - status["gradients"]["received"] >= sent[0] and s,
            60, what="every hostile gradient received",
        )  # fmt: skip
        grads = final["gradients"]
        assert grads["received"] == sent[0] and grads["applied"] == 0, grads
        assert _counted(grads["rejected"]) == sent[0], grads
        assert "internal_error" not in grads["rejected"], grads
        weights1, arrays1 = decode(
            query_bytes(bus_session, keys.learner_weights)[0], WeightsMessage
        )
        assert weights1.version == weights0.version == final["version"]
        assert arrays1["params"].tobytes() == params0  # bit-identical
        assert learner.poll() is None
    finally:
        output = stop(learner, timeout=60)
    assert learner.returncode == 0, output[-3000:]
    assert "Traceback" not in output, output[-3000:]


# ------------------------------------------------------------------------------ replay


def _batch(rows: int = 4, width: int = 3, /, **override) -> dict[str, np.ndarray]:
    arrays = {
        "obs": np.zeros((rows, width), np.float32),
        "action": np.zeros(rows, np.int64),
        "reward": np.zeros(rows, np.float32),
        "next_obs": np.zeros((rows, width), np.float32),
        "terminated": np.zeros(rows, bool),
        "truncated": np.zeros(rows, bool),
    }
    arrays.update(override)
    return {k: v for k, v in arrays.items() if v is not None}


def _bad_batches() -> st.SearchStrategy[bytes]:
    header = TransitionBatch(actor_id="fuzz", actor_kind="env", env_id="fuzz-v0", seq=0)
    names = ["obs", "action", "reward", "next_obs", "terminated", "truncated"]
    missing = st.sampled_from(names).map(lambda n: encode(header, _batch(**{n: None})))
    ragged = st.sampled_from(names).map(lambda n: encode(header, _batch(**{n: _batch(5)[n]})))
    nan = st.sampled_from(["obs", "reward", "next_obs"]).map(
        lambda n: encode(header, _batch(**{n: np.full_like(_batch()[n], np.nan)}))
    )
    return st.one_of(malformed("transitions"), missing, ragged, nan)


def _reply(bus_session, key: str, payload: bytes) -> bytes:
    replies = query_bytes(bus_session, key, payload, timeout=20.0)
    assert replies, f"no answer on {key}"
    return replies[0]


def test_fuzz_replay_doors(bus_env, bus_session, namespace: str, tmp_path: Path) -> None:
    keys = Keys(namespace)
    replay = start(
        ["-m", "seasnake.services.replay", "--data-dir", str(tmp_path / "replay")], env=bus_env
    )
    try:
        before = wait_until(
            lambda: query_json(bus_session, keys.replay_status, 1.0), 60, what="replay"
        )
        counted = [0]

        @DOOR
        @given(_bad_batches())
        def stream(frame: bytes) -> None:
            bus_session.put(keys.replay_stream_from("fuzz"), frame, **BLOCK)
            counted[0] += 1

        @DOOR
        @given(_bad_batches())
        def insert(frame: bytes) -> None:
            ack, _ = decode(_reply(bus_session, keys.replay_insert_from("fuzz"), frame), InsertAck)
            assert ack.status == "rejected" and ack.reason, ack
            counted[0] += 1

        @DOOR
        @given(st.binary(max_size=400) | malformed("trial_upload"))
        def trials(data: bytes) -> None:
            upload = encode(
                TrialUpload(actor_id="fuzz", seq=0), {"mcap": np.frombuffer(data, np.uint8)}
            )
            for frame in (upload, data):
                ack, _ = decode(
                    _reply(bus_session, keys.replay_trials_from("fuzz"), frame), InsertAck
                )
                assert ack.status == "rejected", ack
                counted[0] += 1

        @DOOR
        @given(
            _json.map(lambda v: json.dumps(v).encode())
            | st.sampled_from([b'{"paths": "/etc"}', b'{"paths": ["/etc", "/proc"]}'])
            | st.binary(max_size=100)
            | st.integers(33, 100_000).map(lambda n: b"[" * n)
        )
        def ingest(payload: bytes) -> None:
            answer = json.loads(_reply(bus_session, keys.replay_ingest, payload))
            assert answer.get("error") or not answer.get("stored"), answer
            counted[0] += 1

        @DOOR
        @given(malformed("episode_request") | st.binary(max_size=100))
        def sample(payload: bytes) -> None:
            for key in (keys.replay_sample_episodes, keys.replay_sample_transitions):
                assert _reply(bus_session, key, payload)
                counted[0] += 1

        @DOOR
        @given(st.binary(max_size=100))
        def status(payload: bytes) -> None:
            assert json.loads(_reply(bus_session, keys.replay_status, payload))

        for door in (stream, insert, trials, ingest, sample, status):
            door()
            assert replay.poll() is None, door.__name__

        def refused(status: dict) -> int:
            # rate_limited: a well-formed sample request, refused while there is nothing to sample
            return _counted(status["rejected"]) + status["rate_limited"]

        def all_counted() -> dict | None:
            s = query_json(bus_session, keys.replay_status, 2.0)
            return s if s and refused(s) - refused(before) >= counted[0] else None

        try:
            final = wait_until(all_counted, 60, what="every hostile request counted")
        except AssertionError:
            raise AssertionError(
                (counted[0], query_json(bus_session, keys.replay_status, 2.0))
            ) from None
        assert refused(final) - refused(before) == counted[0], final
        assert all(t["alive"] and t["restarts"] == 0 for t in final["threads"].values()), final
        assert "internal_error" not in final["rejected"], final["rejected"]
        assert final["transitions"] == 0 and final["trials"] == 0, final
        # still serving: a valid insert is stored
        good = TransitionBatch(actor_id="good", actor_kind="env", env_id="fuzz-v0", seq=0)
        ack, _ = decode(
            _reply(bus_session, keys.replay_insert_from("good"), encode(good, _batch())), InsertAck
        )
        assert ack.status == "stored", ack
    finally:
        output = stop(replay, timeout=60)
    assert replay.returncode == 0, output[-3000:]
    assert "Traceback" not in output, output[-3000:]


# ------------------------------------------------------------------------------ body and window


def _counters(output: str) -> dict:
    lines = [line for line in output.splitlines() if line.startswith('{"steps"')]
    assert lines, output[-3000:]
    return json.loads(lines[-1])


def test_fuzz_body_and_window_doors(bus_env, bus_session, namespace: str, tmp_path: Path) -> None:
    """The body subscribes to its windows' actions, a window to the body's steps, both to the
    learner's weights: hostile frames on all three leave both up, and counted."""
    keys = Keys(namespace)
    procs = {
        "learner": start(
            ["-m", "seasnake.services.learner", "--checkpoint-dir", str(tmp_path / "ck")],
            env=bus_env,
        )
    }
    try:
        wait_until(lambda: query_json(bus_session, keys.learner_status, 1.0), 60, what="learner")
        procs["body"] = start(
            ["-m", "seasnake.services.actors", "body", "--actor-id", "body", "--body-id", "body",
             "--seed", "1", "--deadline", "0.05"],
            env=bus_env,
        )  # fmt: skip
        procs["window"] = start(
            ["-m", "seasnake.services.actors", "window", "--window", "0", "--actor-id", "w0",
             "--body-id", "body"],
            env=bus_env,
        )  # fmt: skip
        wait_until(
            lambda: next(
                (a["applied"] for a in query_json(bus_session, keys.learner_status, 1.0)["actors"]
                 if a["id"] == "w0"), 0,
            ),
            240, interval_s=0.3, what="the window learning",
        )  # fmt: skip
        sent = {"action": 0}

        def put(key: str, frame: bytes) -> None:
            bus_session.put(key, frame, **BLOCK)

        @DOOR
        @given(
            malformed("window_action")
            | st.builds(
                lambda w, s: encode(WindowAction(body_id="body", window=w, step=s, action=0)),
                st.integers(6, 63),
                st.integers(0, 2**31),
            )
        )
        def action(frame: bytes) -> None:
            put(keys.body_action("body", 0), frame)
            sent["action"] += 1

        @DOOR
        @given(
            malformed("body_step")
            | st.sampled_from(
                [np.full((6, 7), np.nan, np.float32), np.zeros((0, 7), np.float32),
                 np.zeros((6, 3), np.float32)]
            ).map(lambda states: _step(states))
        )  # fmt: skip
        def step(frame: bytes) -> None:
            put(keys.body_step("body"), frame)

        @DOOR
        @given(malformed("weights"))
        def weights(frame: bytes) -> None:
            put(keys.learner_weights, frame)

        for door in (action, step, weights):
            door()
        for name in ("body", "window", "learner"):
            assert procs[name].poll() is None, (name, stop(procs[name])[-3000:])
        applied = next(
            a["applied"]
            for a in query_json(bus_session, keys.learner_status, 1.0)["actors"]
            if a["id"] == "w0"
        )
        wait_until(
            lambda: next(
                a["applied"] for a in query_json(bus_session, keys.learner_status, 1.0)["actors"]
                if a["id"] == "w0"
            ) > applied,
            240, interval_s=0.3, what="the window still learning after the fuzzing",
        )  # fmt: skip
    finally:
        outputs = {name: stop(proc, timeout=60) for name, proc in procs.items()}
    for name, proc in procs.items():
        assert proc.returncode in (0, -signal.SIGTERM), (name, outputs[name][-3000:])
        assert "Traceback" not in outputs[name], (name, outputs[name][-3000:])
    body = _counters(outputs["body"])
    assert _counted(body["rejected"]) >= sent["action"], body
    window = _counters(outputs["window"])
    assert _counted(window["rejected"]) > 0, window
    assert set(body["rejected"]) <= {*FRAME_REASONS, "wrong_window", "late"}, body


def _step(states: np.ndarray) -> bytes:
    return encode(BodyStep(body_id="body", episode=0, step=1), {"states": states})

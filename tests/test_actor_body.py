"""Body and window workers on bad input: malformed or out-of-step frames are counted, never
crash, and a window that does not answer gets "no change"."""

from __future__ import annotations

import json

import numpy as np
from processes import start, stop, wait_until

from seasnake.common.codec import decode, encode
from seasnake.common.keys import Keys
from seasnake.common.messages.body import BodyStep, WindowAction
from seasnake.services.actors.body import NO_CHANGE, ActionCollector


def _action(window: int, step: int, action: int, body_id: str = "b") -> bytes:
    return encode(WindowAction(body_id=body_id, window=window, step=step, action=action))


def test_collector_fills_missing_windows_with_no_change_and_counts_bad_answers() -> None:
    collector = ActionCollector("b", n_windows=6)
    collector.open(step=5)
    collector.offer(b"garbage")
    collector.offer(_action(0, 5, 7, body_id="other"))
    collector.offer(_action(1, 4, 7))  # an answer to the previous step
    collector.offer(_action(0, 5, 8))
    collector.offer(_action(2, 5, 0))
    actions, missing = collector.collect(deadline_s=0.01)
    assert actions.tolist() == [8, NO_CHANGE, 0, NO_CHANGE, NO_CHANGE, NO_CHANGE]
    assert missing == [1, 3, 4, 5]
    assert collector.rejected == {"bad_frame": 1, "wrong_window": 1, "late": 1}
    collector.offer(_action(3, 5, 1))  # after the deadline: late, not applied anywhere
    assert collector.rejected["late"] == 2


def test_collector_returns_as_soon_as_every_window_answered() -> None:
    collector = ActionCollector("b", n_windows=2)
    collector.open(step=0)
    collector.offer(_action(0, 0, 3))
    collector.offer(_action(1, 0, 5))
    actions, missing = collector.collect(deadline_s=30.0)  # would block 30 s otherwise
    assert actions.tolist() == [3, 5] and missing == []


def test_window_worker_answers_valid_steps_and_counts_bad_ones(
    bus_env: dict[str, str], bus_session, namespace: str
) -> None:
    keys = Keys(namespace)
    learner = start(["-m", "seasnake.cli.app", "learner"], env=bus_env)
    window = start(
        ["-m", "seasnake.services.actors", "window", "--window", "4", "--body-id", "b",
         "--actor-id", "w4"],
        env=bus_env,
    )  # fmt: skip
    answers: list[WindowAction] = []
    sub = bus_session.declare_subscriber(
        keys.body_action("b", "*"),
        lambda s: answers.append(decode(s.payload.to_bytes(), WindowAction)[0]),
    )
    try:
        step_key = keys.body_step("b")
        states = np.zeros((6, 7), dtype=np.float32)

        def valid(step: int) -> bytes:
            return encode(BodyStep(body_id="b", episode=0, step=step), {"states": states})

        # until the worker is subscribed and has weights, offer step 0 again and again
        wait_until(
            lambda: answers or bus_session.put(step_key, valid(0)), 90, interval_s=0.5,
            what="the window worker's first answer",
        )  # fmt: skip
        bus_session.put(step_key, b"garbage")
        bus_session.put(
            step_key,
            encode(
                BodyStep(body_id="b", episode=0, step=1),
                {"states": np.zeros((6, 3), dtype=np.float32)},
            ),
        )
        bus_session.put(
            step_key,
            encode(
                BodyStep(body_id="b", episode=0, step=2),
                {"states": np.full((6, 7), np.nan, dtype=np.float32)},
            ),
        )
        for step in (10, 11, 12):
            bus_session.put(step_key, valid(step))
            wait_until(lambda n=step: any(a.step == n for a in answers), 30, what=f"answer {step}")
        assert {a.step for a in answers} == {0, 10, 11, 12}
        assert all(a.window == 4 and a.actor_id == "w4" and 0 <= a.action < 9 for a in answers)
        assert window.poll() is None
    finally:
        sub.undeclare()
        output = stop(window)
        stop(learner)
    counters = json.loads([line for line in output.splitlines() if line.startswith("{")][-1])
    rejected = counters["rejected"]
    skipped = rejected.pop("skipped_late", 0)  # repeats of step 0 that queued up
    assert rejected == {"bad_frame": 1, "bad_shape": 1, "non_finite": 1}
    assert counters["steps"] + skipped >= 4


def _weights_queryable(bus_session, keys: Keys):
    """A stand-in learner that answers the weights get with version 1 of the window policy."""
    from seasnake.common.messages.learner import WeightsMessage
    from seasnake.common.model import ActorCritic, window_policy_spec

    spec = window_policy_spec()
    params = ActorCritic(spec).flat_params()
    frame = encode(WeightsMessage(version=1, model=spec, learner_id="fake"), {"params": params})
    return bus_session.declare_queryable(
        keys.learner_weights, lambda q: q.reply(keys.learner_weights, frame)
    )


def test_window_worker_without_window_flag_serves_its_replica_number(
    bus_env: dict[str, str], bus_session, namespace: str
) -> None:
    keys = Keys(namespace)
    env = {k: v for k, v in bus_env.items() if k != "SEASNAKE_WINDOW"}
    env["SEASNAKE_REPLICA"] = "3"  # what `seasnake up` sets for replica 3 of a service
    learner = _weights_queryable(bus_session, keys)
    window = start(
        ["-m", "seasnake.services.actors", "window", "--body-id", "b", "--actor-id", "w-r3"],
        env=env,
    )
    answers: list[WindowAction] = []
    sub = bus_session.declare_subscriber(
        keys.body_action("b", "*"),
        lambda s: answers.append(decode(s.payload.to_bytes(), WindowAction)[0]),
    )
    try:
        states = np.zeros((6, 7), dtype=np.float32)
        frame = encode(BodyStep(body_id="b", episode=0, step=0), {"states": states})
        step_key = keys.body_step("b")
        wait_until(
            lambda: answers or window.poll() is not None or bus_session.put(step_key, frame),
            60, interval_s=0.3, what="the window worker's first answer",
        )  # fmt: skip
        assert window.poll() is None
        assert answers[0].window == 3 and answers[0].actor_id == "w-r3"
    finally:
        sub.undeclare()
        learner.undeclare()
        output = stop(window)
    assert "Traceback" not in output, output


def test_body_refuses_a_deadline_that_is_not_positive(bus_env: dict[str, str]) -> None:
    """``--deadline 0`` is a usage error (exit 2) before the snake is built; it used to fail
    validating the first BodyStep, with a traceback, after connecting and building the env."""
    import subprocess
    import sys

    from processes import REPO

    result = subprocess.run(
        [sys.executable, "-m", "seasnake.services.actors", "body", "--deadline", "0",
         "--max-steps", "1"],
        cwd=REPO, env=bus_env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert "--deadline" in result.stderr and "Traceback" not in result.stderr

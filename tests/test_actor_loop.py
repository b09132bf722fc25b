"""The one actor loop (``services/actors/loop.py``) and the status replies' rate meter: a real
gymnasium environment, a real stop event, the meter on a clock the test moves."""

from __future__ import annotations

import logging
import threading
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from seasnake.common import rate_meter
from seasnake.common.rate_meter import RateMeter
from seasnake.common.roles import Actor, Step
from seasnake.services.actors.loop import ActorLoop
from seasnake.services.actors.runtime import ActorContext


class RecordingActor(Actor):
    """Always pushes the cart left; remembers what the loop told it."""

    def __init__(self) -> None:
        self.firsts: list[np.ndarray] = []
        self.steps: list[Step] = []
        self.updates = 0

    def select_action(self, observation: Any) -> int:
        return 0

    def observe_first(self, observation: Any) -> None:
        self.firsts.append(observation)

    def observe(self, step: Step) -> None:
        self.steps.append(step)

    def update(self) -> None:
        self.updates += 1


def _context(stop: threading.Event | None = None) -> ActorContext:
    return ActorContext(None, None, "loop-test", "env", stop or threading.Event())  # type: ignore[arg-type]


def test_the_environment_loop_counts_steps_and_episodes_and_tears_down_last_to_first() -> None:
    env = gym.make("CartPole-v1")
    actor = RecordingActor()
    closed: list[str] = []
    loop = ActorLoop(_context(), logging.getLogger("test"), counters=("env_steps", "episodes"))
    loop.on_exit(lambda: closed.append("env"), lambda: closed.append("adder"))
    with loop:
        loop.run_episodes(env, actor, seed=3, max_steps=100)
    env.close()
    assert loop.counters["env_steps"] == 100 == len(actor.steps) == actor.updates
    ended = [s for s in actor.steps if s.ended]
    assert loop.counters["episodes"] == len(ended) >= 5  # always left: episodes of ~10 steps
    assert len(actor.firsts) == len(ended) + 1  # the first reset and one after each episode
    # the return on the ending step is the sum of the episode's rewards (CartPole: 1 per step)
    lengths = np.diff([-1] + [i for i, s in enumerate(actor.steps) if s.ended])
    assert [s.episode_return for s in ended] == [float(n) for n in lengths]
    assert all(s.episode_return is None for s in actor.steps if not s.ended)
    assert loop.mean_return() == pytest.approx(float(np.mean(lengths)))
    assert closed == ["adder", "env"]
    # each step hands the actor the observation it acted on and the next one
    for before, after in zip(actor.steps, actor.steps[1:], strict=False):
        if not before.ended:
            np.testing.assert_array_equal(before.next_obs, after.obs)


def test_the_loop_stops_on_the_stop_request_and_on_a_step_that_says_so() -> None:
    stop = threading.Event()
    loop = ActorLoop(_context(stop), logging.getLogger("test"), counters=("steps",))

    def step() -> bool:
        loop.counters["steps"] += 1
        if loop.counters["steps"] == 7:
            stop.set()  # a signal arriving during the 7th step
        return True

    loop.run(step)
    assert loop.counters["steps"] == 7
    stop.clear()
    calls: list[int] = []

    def three_calls() -> bool:
        calls.append(1)
        return len(calls) < 3

    loop.run(three_calls, loop.at_most(100, "steps"))
    assert len(calls) == 3 and loop.counters["steps"] == 7

    loop.counters["other"] = 3
    loop.run(three_calls, loop.at_most(10, "steps", "other"))
    assert len(calls) == 3  # 7 + 3 >= 10: bounded before any step
    assert loop.result(extra=1) == {"steps": 7, "other": 3, "extra": 1}


def test_the_status_line_is_logged_when_due(caplog: pytest.LogCaptureFixture) -> None:
    loop = ActorLoop(_context(), logging.getLogger("test.status"), counters=("steps",),
                     log_every_s=-1.0)  # fmt: skip
    loop.status = lambda: f"steps {loop.counters['steps']}"
    with caplog.at_level(logging.INFO, logger="test.status"):
        loop.run(lambda: loop.counters.update(steps=1) or True, loop.at_most(3, "steps"))
    assert [r.getMessage() for r in caplog.records] == [
        "loop-test: steps 0", "loop-test: steps 1", "loop-test: steps 2", "loop-test: steps 3"
    ]  # fmt: skip


def test_the_rate_meter_reads_a_young_meter_right_and_a_stalled_one_as_zero(monkeypatch) -> None:
    now = [100.0]
    monkeypatch.setattr(rate_meter.time, "monotonic", lambda: now[0])
    meter = RateMeter(window_s=5.0)
    for _ in range(4):  # 1 s old: 200 items a second, not 200 / 5
        now[0] += 0.25
        meter.add(50)
    assert meter.rate() == pytest.approx(200.0)
    now[0] += 9.0  # 10 s old, steady 40/s over the last 5 s
    for _ in range(5):
        meter.add(40)
        now[0] += 1.0
    assert meter.rate() == pytest.approx(40.0)
    now[0] += 5.1  # nothing for longer than the window
    assert meter.rate() == 0.0 and meter.total == 400

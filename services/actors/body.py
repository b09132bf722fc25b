"""``body`` actor: one simulated snake whose windows are separate processes (the paper's
decentralized structure, over the bus).

Every control step the body publishes a :class:`BodyStep` (each window's 7-number state and the
shared reward of the previous step) and waits, until the step's deadline, for each window's
:class:`WindowAction`. A window that misses the deadline gets "no change" (action 4) and is
counted, so windows may join and leave at any time without stopping the snake. The body streams
the whole snake's transitions to replay; the windows learn from their own rows.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter
from typing import Any

import numpy as np
import zenoh

from seasnake.common.codec import FrameError, decode, encode
from seasnake.common.envs import make_env
from seasnake.common.messages.body import BodyStep, WindowAction
from seasnake.common.roles import Actor, Step
from seasnake.services.actors.loop import ActorLoop
from seasnake.services.actors.replay_adder import ReplayAdder
from seasnake.services.actors.runtime import ActorContext
from seasnake.services.actors.settings import BusClientSettings

log = logging.getLogger("seasnake.actors.body")

ENV_ID = "seasnake/SnakeWindows-v0"
NO_CHANGE = 4


class ActionCollector:
    """Gathers the windows' answers to the current step (filled from the subscriber thread)."""

    def __init__(self, body_id: str, n_windows: int) -> None:
        self.body_id = body_id
        self.n_windows = n_windows
        self._lock = threading.Lock()
        self._complete = threading.Event()
        self._step = -1
        self._actions: dict[int, int] = {}
        self.rejected: Counter[str] = Counter()

    def open(self, step: int) -> None:
        with self._lock:
            self._step = step
            self._actions = {}
            self._complete.clear()

    def offer(self, frame: bytes) -> None:
        try:
            message, _ = decode(frame, WindowAction)
        except FrameError as exc:
            self.rejected[exc.reason] += 1
            return
        with self._lock:
            if message.body_id != self.body_id or message.window >= self.n_windows:
                self.rejected["wrong_window"] += 1
                return
            if message.step != self._step:
                self.rejected["late"] += 1
                return
            self._actions[message.window] = message.action
            if len(self._actions) == self.n_windows:
                self._complete.set()

    def collect(self, deadline_s: float) -> tuple[np.ndarray, list[int]]:
        """Wait until every window answered or the deadline; missing windows get no change."""
        self._complete.wait(deadline_s)
        with self._lock:
            actions = np.full(self.n_windows, NO_CHANGE, dtype=np.int64)
            for window, action in self._actions.items():
                actions[window] = action
            missing = [w for w in range(self.n_windows) if w not in self._actions]
            self._step = -1
        return actions, missing


class BodyActor(Actor):
    """The snake's policy is its windows: each step is published, their answers collected
    until the deadline; every transition goes to replay."""

    def __init__(self, ctx: ActorContext, body_id: str, n_windows: int, deadline_s: float,
                 adder: ReplayAdder) -> None:  # fmt: skip
        self.body_id, self.deadline_s, self.adder = body_id, deadline_s, adder
        self.collector = ActionCollector(body_id, n_windows)
        self.publisher = ctx.session.declare_publisher(
            ctx.keys.body_step(body_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.subscriber = ctx.session.declare_subscriber(
            ctx.keys.body_action(body_id, "*"), lambda s: self.collector.offer(s.payload.to_bytes())
        )
        self.alive = ctx.session.liveliness().declare_token(ctx.keys.body_alive(body_id))
        self.missed: Counter[int] = Counter()
        self.episode, self.step, self.reward = 0, 0, 0.0

    def publish(self, states: np.ndarray, **fields: Any) -> None:
        header = BodyStep(body_id=self.body_id, episode=self.episode, step=self.step,
                          deadline_s=self.deadline_s, **fields)  # fmt: skip
        self.publisher.put(encode(header, {"states": np.asarray(states, dtype=np.float32)}))

    def select_action(self, observation: np.ndarray) -> np.ndarray:
        self.collector.open(self.step)
        self.publish(observation, reward=self.reward)
        actions, missing = self.collector.collect(self.deadline_s)
        self.missed.update(missing)
        return actions

    def observe(self, step: Step) -> None:
        self.adder.add(step.obs, step.action, step.reward, step.next_obs, step.terminated,
                       step.truncated)  # fmt: skip
        self.step, self.reward = self.step + 1, step.reward
        if step.episode_return is not None:
            self.publish(step.next_obs, reward=step.reward, done=True, truncated=step.truncated)
            log.info("%s: episode %d return %.3f", self.body_id, self.episode, step.episode_return)
            self.episode, self.step, self.reward = self.episode + 1, 0, 0.0


def run_body(
    ctx: ActorContext,
    body_id: str,
    *,
    env_kwargs: dict[str, Any] | None = None,
    seed: int | None = None,
    deadline_s: float = 0.05,
    clients: BusClientSettings | None = None,
    max_steps: int | None = None,
    log_every_s: float = 10.0,
) -> dict[str, Any]:
    """Run the snake until stopped (or ``max_steps`` control steps); return its counters."""
    env = make_env(ENV_ID, {"seed": seed, **(env_kwargs or {})})
    adder = ReplayAdder(ctx.session, ctx.keys, ctx.actor_id, "body", ENV_ID, clients)
    actor = BodyActor(ctx, body_id, int(env.observation_space.shape[0]), deadline_s, adder)
    loop = ActorLoop(ctx, log, counters=("steps", "episodes"), log_every_s=log_every_s,
                     name=body_id)  # fmt: skip
    loop.status = lambda: (
        f"steps {loop.counters['steps']} episodes {loop.counters['episodes']} missed "
        f"{dict(actor.missed)} rejected {dict(actor.collector.rejected)} transitions sent "
        f"{adder.sent_transitions}"
    )
    loop.on_exit(env.close, actor.publisher.undeclare, actor.subscriber.undeclare,
                 actor.alive.undeclare, adder.close)  # fmt: skip
    with loop:
        loop.run_episodes(env, actor, seed=seed, max_steps=max_steps, count="steps")
    return loop.result(missed=dict(actor.missed), rejected=dict(actor.collector.rejected))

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
import time
from collections import Counter
from typing import Any

import numpy as np
import zenoh

from seasnake.common.codec import FrameError, decode, encode
from seasnake.common.envs import make_env
from seasnake.common.messages.body import BodyStep, WindowAction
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
    n_windows = int(env.observation_space.shape[0])
    collector = ActionCollector(body_id, n_windows)
    step_pub = ctx.session.declare_publisher(
        ctx.keys.body_step(body_id), congestion_control=zenoh.CongestionControl.BLOCK
    )
    action_sub = ctx.session.declare_subscriber(
        ctx.keys.body_action(body_id, "*"), lambda s: collector.offer(s.payload.to_bytes())
    )
    alive = ctx.session.liveliness().declare_token(ctx.keys.body_alive(body_id))
    adder = ReplayAdder(ctx.session, ctx.keys, ctx.actor_id, "body", ENV_ID, clients)
    missed: Counter[int] = Counter()
    counters: dict[str, Any] = {"steps": 0, "episodes": 0}
    episode, step, reward = 0, 0, 0.0
    episode_return = 0.0
    last_log = time.monotonic()

    def publish(states: np.ndarray, **fields: Any) -> None:
        header = BodyStep(
            body_id=body_id, episode=episode, step=step, deadline_s=deadline_s, **fields
        )
        step_pub.put(encode(header, {"states": np.asarray(states, dtype=np.float32)}))

    try:
        obs, _ = env.reset(seed=seed)
        while not ctx.stop.is_set() and (max_steps is None or counters["steps"] < max_steps):
            collector.open(step)
            publish(obs, reward=reward)
            actions, missing = collector.collect(deadline_s)
            for window in missing:
                missed[window] += 1
            next_obs, reward, terminated, truncated, _ = env.step(actions)
            reward = float(reward)
            episode_return += reward
            adder.add(obs, actions, reward, next_obs, terminated, truncated)
            counters["steps"] += 1
            step += 1
            obs = next_obs
            if terminated or truncated:
                publish(obs, reward=reward, done=True, truncated=bool(truncated))
                log.info("%s: episode %d return %.3f", body_id, episode, episode_return)
                counters["episodes"] += 1
                episode, step, reward, episode_return = episode + 1, 0, 0.0, 0.0
                obs, _ = env.reset()
            if time.monotonic() - last_log > log_every_s:
                last_log = time.monotonic()
                log.info(
                    "%s: steps %d episodes %d missed %s rejected %s transitions sent %d",
                    body_id, counters["steps"], counters["episodes"], dict(missed),
                    dict(collector.rejected), adder.sent_transitions,
                )  # fmt: skip
    finally:
        adder.close()
        alive.undeclare()
        action_sub.undeclare()
        step_pub.undeclare()
        env.close()
    counters.update(missed=dict(missed), rejected=dict(collector.rejected))
    return counters

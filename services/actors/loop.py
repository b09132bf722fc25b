"""The one actor loop, after Acme's ``EnvironmentLoop``: what every actor kind does alike.

:class:`ActorLoop` owns an actor process's counters (env steps, episodes, the last 20 episode
returns), its status line every ``log_every_s``, the stop request (``ctx.stop``, set by SIGTERM
and SIGINT in ``runtime.py``) and an optional bound, and the teardown (bus declarations, adders,
clients and environments closed in reverse order of registration, however the loop ended).
:meth:`ActorLoop.run_episodes` is the environment loop proper: an
:class:`~seasnake.common.roles.Actor` (``select_action``, ``observe_first``, ``observe``,
``update``) stepped through a gymnasium environment. Actors not stepped env by env (a window
answering a remote body, the offline worker sampling replay, the recorder) give
:meth:`ActorLoop.run` one step of their own::

    loop = ActorLoop(ctx, log, counters=("env_steps", "episodes"), status=lambda: "...")
    loop.on_exit(env.close, learner.close, adder.close)  # closed last to first
    with loop:
        if learner.wait_ready():
            loop.run_episodes(env, actor, seed=seed, max_steps=max_steps)
    counters = loop.result(mean_return=loop.mean_return())
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from contextlib import ExitStack
from typing import Any

import gymnasium as gym
import numpy as np

from seasnake.common.roles import Actor, Step
from seasnake.services.actors.runtime import ActorContext


class Backoff:
    """Waits that double from ``initial_s`` to ``max_s`` while a peer is away or refuses."""

    def __init__(self, stop: threading.Event, initial_s: float, max_s: float) -> None:
        self.stop, self.initial_s, self.max_s = stop, initial_s, max_s
        self.delay = initial_s

    def wait(self) -> bool:
        """Wait the current delay, then double it; ``True`` if stopped meanwhile."""
        stopped = self.stop.wait(self.delay)
        self.delay = min(self.delay * 2, self.max_s)
        return stopped

    def reset(self) -> None:
        self.delay = self.initial_s


#: episode returns kept for the mean the status line and the final counters report
RECENT_EPISODES = 20


class ActorLoop:
    """Counting, the status line, the stop request and the teardown of one actor process."""

    def __init__(
        self,
        ctx: ActorContext,
        log: logging.Logger,
        *,
        counters: Iterable[str] = (),
        status: Callable[[], str] | None = None,
        log_every_s: float = 10.0,
        name: str | None = None,
    ) -> None:
        self.ctx = ctx
        self.log = log
        self.name = name or ctx.actor_id
        self.counters: Counter[str] = Counter(dict.fromkeys(counters, 0))
        self.recent: deque[float] = deque(maxlen=RECENT_EPISODES)
        self.status = status
        self.log_every_s = log_every_s
        self._last_log = time.monotonic()
        self._teardown = ExitStack()

    # teardown --------------------------------------------------------------------------------
    def on_exit(self, *closers: Callable[[], object]) -> None:
        """Call these when the loop ends, the last registered first (so register in the order
        things were opened)."""
        for close in closers:
            self._teardown.callback(close)

    def close(self) -> None:
        self._teardown.close()

    def __enter__(self) -> ActorLoop:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # the stop request and the status line ----------------------------------------------------
    def stopped(self) -> bool:
        return self.ctx.stop.is_set()

    def backoff(self, initial_s: float, max_s: float) -> Backoff:
        return Backoff(self.ctx.stop, initial_s, max_s)

    def at_most(self, limit: int | None, *counters: str) -> Callable[[], bool]:
        """A bound for :meth:`run`: the sum of ``counters`` reached ``limit`` (``None``: never)."""
        return lambda: limit is not None and sum(self.counters[c] for c in counters) >= limit

    def running(self, bound: Callable[[], bool] | None = None) -> bool:
        """Whether to take another step (not stopped, not bounded); logs the status when due."""
        if self.status is not None and time.monotonic() - self._last_log > self.log_every_s:
            self._last_log = time.monotonic()
            self.log.info("%s: %s", self.name, self.status())
        return not self.stopped() and not (bound is not None and bound())

    # counting ----------------------------------------------------------------------------------
    def episode(self, episode_return: float) -> None:
        self.counters["episodes"] += 1
        self.recent.append(episode_return)

    def mean_return(self) -> float | None:
        return float(np.mean(self.recent)) if self.recent else None

    def mean_text(self, digits: int = 1) -> str:
        """The recent mean return for a status line (``nan`` before the first episode)."""
        mean = self.mean_return()
        return f"{float('nan') if mean is None else mean:.{digits}f}"

    def result(self, **extra: Any) -> dict[str, Any]:
        """The counters to report when the actor ends, with ``extra`` added."""
        return {**self.counters, **extra}  # the counters named first, then any others

    # the loops ---------------------------------------------------------------------------------
    def run(self, step: Callable[[], bool | None], bound: Callable[[], bool] | None = None) -> None:
        """``step()`` until stopped, bounded, or ``step`` returns ``False``."""
        while self.running(bound):
            if step() is False:
                return

    def run_episodes(
        self,
        env: gym.Env,
        actor: Actor,
        *,
        seed: int | None = None,
        max_steps: int | None = None,
        count: str = "env_steps",
    ) -> None:
        """Step ``actor`` through ``env`` (reset at each episode's end) until stopped or
        ``max_steps`` steps (counted in ``counters[count]``)."""
        obs, _ = env.reset(seed=seed)
        actor.observe_first(obs)
        episode_return = 0.0
        bound = self.at_most(max_steps, count)
        while self.running(bound):
            action = actor.select_action(obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            self.counters[count] += 1
            episode_return += float(reward)
            ended = bool(terminated or truncated)
            if ended:
                self.episode(episode_return)
            actor.observe(
                Step(obs, action, float(reward), next_obs, bool(terminated), bool(truncated), info,
                     episode_return if ended else None)
            )  # fmt: skip
            obs = next_obs
            if ended:
                episode_return = 0.0
                obs, _ = env.reset()
                actor.observe_first(obs)
            actor.update()

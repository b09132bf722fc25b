"""``env`` actor: one gymnasium environment copy (any registered id) as an A3C worker.

The loop: act with the current copy for up to ``n_steps`` steps or until the episode ends, stream
each transition to replay, take the newest weights if the rollout was slow (asking the learner
for them when it moved on by more than ``refresh_versions`` meanwhile), push the rollout's
gradient computed on them. Refreshing first (``A3CSettings.refresh_after_s``) is what
lets a slow simulated snake train beside fast offline workers: its 89-step rollout takes ~2 s
while the learner moves ~300 versions on, so a gradient on the rollout's own weights is rejected
as stale (all of them in the 10-minute paper run of ``docs/results.md``, none with the get); the
price is that the rollout's actions come from weights slightly older than the gradient's. Row
environments (``seasnake/SnakeWindows-v0``: obs ``(6, 7)``, ``MultiDiscrete([9] * 6)``) apply the
one policy to every row, as the paper's windows share one network.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np

from seasnake.common.model import ModelSpec
from seasnake.services.actors.a3c import RolloutBuilder
from seasnake.services.actors.replay_adder import ReplayAdder
from seasnake.services.actors.runtime import ActorContext
from seasnake.services.actors.settings import A3CSettings, BusClientSettings
from seasnake.services.actors.worker import A3CWorker, same_shape_check

log = logging.getLogger("seasnake.actors.env")


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """``gymnasium.make`` after importing the project's registrations."""
    if env_id.startswith("seasnake/"):
        import seasnake.common.envs  # noqa: F401 - registers seasnake/* ids

    return gym.make(env_id, **(env_kwargs or {}))


def run_env_actor(
    ctx: ActorContext,
    env_id: str,
    *,
    env_kwargs: dict[str, Any] | None = None,
    seed: int | None = None,
    settings: A3CSettings | None = None,
    clients: BusClientSettings | None = None,
    max_steps: int | None = None,
    log_every_s: float = 10.0,
) -> dict[str, Any]:
    """Run until stopped (or ``max_steps`` env steps); return the actor's counters."""
    settings = settings or A3CSettings()
    env = make_env(env_id, env_kwargs)
    expected = ModelSpec.from_spaces(env.observation_space, env.action_space)
    worker = A3CWorker(ctx, same_shape_check(expected), settings, clients)
    adder = ReplayAdder(ctx.session, ctx.keys, ctx.actor_id, ctx.kind, env_id, clients)
    counters: dict[str, Any] = {"env_steps": 0, "episodes": 0, "gradients": 0}
    recent: deque[float] = deque(maxlen=20)
    try:
        if not worker.wait_ready():
            return counters
        log.info("%s: %s with weights v%d", ctx.actor_id, env_id, worker.version)
        obs, _ = env.reset(seed=seed)
        rollout = RolloutBuilder()
        episode_return, finished = 0.0, []
        last_log = rollout_began = time.monotonic()
        rollout_version = worker.version
        while not ctx.stop.is_set() and (max_steps is None or counters["env_steps"] < max_steps):
            assert worker.model is not None
            action = worker.model.act(obs)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            counters["env_steps"] += 1
            episode_return += float(reward)
            adder.add(obs, action, float(reward), next_obs, terminated, truncated)
            rollout.append(obs, action, float(reward), terminated)
            obs = next_obs
            ended = terminated or truncated
            if ended:
                finished.append(episode_return)
                recent.append(episode_return)
                counters["episodes"] += 1
                episode_return = 0.0
            if ended or len(rollout) >= settings.n_steps:
                steps = len(rollout)
                took = time.monotonic() - rollout_began
                if settings.refresh_after_s is not None and took > settings.refresh_after_s:
                    worker.sync()  # the newest weights the subscriber holds
                    if worker.version - rollout_version > settings.refresh_versions:
                        # the learner moved on fast during the rollout, and its newest
                        # published frame can trail it by a backlog: ask it
                        worker.source.fetch()
                        worker.sync()
                batch = rollout.drain(obs, terminated)
                worker.learn(
                    batch.obs,
                    batch.actions,
                    batch.returns(worker.model, settings.gamma),
                    env_steps=steps,
                    episode_returns=finished,
                )
                counters["gradients"] += 1
                finished = []
                if ended:
                    obs, _ = env.reset()
                if not worker.wait_for_learner():
                    break
                rollout_began = time.monotonic()
                rollout_version = worker.version
            if time.monotonic() - last_log > log_every_s:
                last_log = time.monotonic()
                mean = float(np.mean(recent)) if recent else float("nan")
                log.info(
                    "%s: steps %d episodes %d mean return %.1f weights v%d pushed %d "
                    "dropped %d transitions sent %d",
                    ctx.actor_id, counters["env_steps"], counters["episodes"], mean,
                    worker.version, worker.pusher.sent, worker.pusher.dropped,
                    adder.sent_transitions,
                )  # fmt: skip
    finally:
        adder.close()
        worker.close()
        env.close()
    counters.update(
        pushed=worker.pusher.sent, dropped=worker.pusher.dropped,
        transitions=adder.sent_transitions, mean_return=float(np.mean(recent)) if recent else None,
    )  # fmt: skip
    return counters

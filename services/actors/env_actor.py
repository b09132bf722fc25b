"""``env`` actor: one gymnasium environment copy (any registered id) as an A3C worker.

The loop: act with the learner client's copy for up to ``n_steps`` steps or until the episode
ends, stream each transition to replay, then ``learner.before_gradient()`` (after a slow rollout
it takes the newest weights: ``services/learner/client.py``), compute the rollout's gradient on
them and push it. Row environments (``seasnake/SnakeWindows-v0``: obs ``(6, 7)``,
``MultiDiscrete([9] * 6)``) apply the one policy to every row, as the paper's windows share one
network.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np

from seasnake.common.model import ModelSpec
from seasnake.services.actors.a3c import RolloutBuilder, compute_gradient
from seasnake.services.actors.replay_adder import ReplayAdder
from seasnake.services.actors.runtime import ActorContext
from seasnake.services.actors.settings import A3CSettings, BusClientSettings
from seasnake.services.learner.client import (
    LearnerClient,
    LearnerClientSettings,
    same_shape_check,
)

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
    learner_settings: LearnerClientSettings | None = None,
    clients: BusClientSettings | None = None,
    max_steps: int | None = None,
    log_every_s: float = 10.0,
) -> dict[str, Any]:
    """Run until stopped (or ``max_steps`` env steps); return the actor's counters."""
    settings = settings or A3CSettings()
    env = make_env(env_id, env_kwargs)
    expected = ModelSpec.from_spaces(env.observation_space, env.action_space)
    learner = LearnerClient(
        ctx.session, ctx.keys, ctx.actor_id, ctx.kind, same_shape_check(expected),
        learner_settings, stop=ctx.stop,
    )  # fmt: skip
    adder = ReplayAdder(ctx.session, ctx.keys, ctx.actor_id, ctx.kind, env_id, clients)
    counters: dict[str, Any] = {"env_steps": 0, "episodes": 0, "gradients": 0}
    recent: deque[float] = deque(maxlen=20)
    try:
        if not learner.wait_ready():
            return counters
        log.info("%s: %s with weights v%d", ctx.actor_id, env_id, learner.version)
        obs, _ = env.reset(seed=seed)
        rollout = RolloutBuilder()
        episode_return, finished = 0.0, []
        last_log = time.monotonic()
        while not ctx.stop.is_set() and (max_steps is None or counters["env_steps"] < max_steps):
            assert learner.model is not None
            action = learner.model.act(obs)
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
                model = learner.before_gradient()
                batch = rollout.drain(obs, terminated)
                returns = batch.returns(model, settings.gamma)
                grad, stats = compute_gradient(model, batch.obs, batch.actions, returns, settings)
                learner.push(grad, env_steps=steps, episode_returns=finished, stats=stats)
                counters["gradients"] += 1
                finished = []
                if ended:
                    obs, _ = env.reset()
                if not learner.wait_for_learner():
                    break
            if time.monotonic() - last_log > log_every_s:
                last_log = time.monotonic()
                mean = float(np.mean(recent)) if recent else float("nan")
                log.info(
                    "%s: steps %d episodes %d mean return %.1f weights v%d pushed %d "
                    "dropped %d transitions sent %d",
                    ctx.actor_id, counters["env_steps"], counters["episodes"], mean,
                    learner.version, learner.sent, learner.dropped, adder.sent_transitions,
                )  # fmt: skip
    finally:
        adder.close()
        learner.close()
        env.close()
    counters.update(
        pushed=learner.sent, dropped=learner.dropped,
        transitions=adder.sent_transitions, mean_return=float(np.mean(recent)) if recent else None,
    )  # fmt: skip
    return counters

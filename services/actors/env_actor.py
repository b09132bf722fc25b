"""``env`` actor: one gymnasium environment copy (any registered id) as an A3C worker.

The loop: act with the learner client's copy for up to ``n_steps`` steps or until the episode
ends, stream each transition to replay, then ``learner.before_gradient()`` (after a slow rollout
it takes the newest weights: ``services/learner/client.py``), compute the rollout's gradient on
them and push it. Row environments (``seasnake/SnakeWindows-v0``: obs ``(6, 7)``,
``MultiDiscrete([9] * 6)``) apply the one policy to every row, as the paper's windows share one
network.

With ``exploration`` set (``seasnake actor env --explore``), the actor only acts and streams,
for the replay learner (``seasnake learner --kind ddpg``): it runs the learner's deterministic
policy plus exploration noise (:mod:`seasnake.common.exploration`: Gaussian or
Ornstein-Uhlenbeck), uniformly random actions for its first ``random_steps``, streams every
transition to replay, takes the newest published weights every ``weights_every`` steps and at
each episode's end, and never sends a gradient. Any number of them can join.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from seasnake.common.envs import make_env
from seasnake.common.exploration import ExplorationSettings, exploring_action
from seasnake.common.flat_observation import flat_observation_dim
from seasnake.common.model import ModelSpec
from seasnake.services.actors.a3c import RolloutBuilder, compute_gradient
from seasnake.services.actors.episode_log import EpisodeLog
from seasnake.services.actors.replay_adder import ReplayAdder
from seasnake.services.actors.runtime import ActorContext
from seasnake.services.actors.settings import A3CSettings, BusClientSettings
from seasnake.services.learner.client import (
    LearnerClient,
    LearnerClientSettings,
    same_shape_check,
)

log = logging.getLogger("seasnake.actors.env")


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
    exploration: ExplorationSettings | None = None,
    episode_dir: Path | None = None,
) -> dict[str, Any]:
    """Run until stopped (or ``max_steps`` env steps); return the actor's counters."""
    if exploration is not None:
        return run_exploring_actor(
            ctx,
            env_id,
            exploration,
            env_kwargs=env_kwargs,
            seed=seed,
            learner_settings=learner_settings,
            clients=clients,
            max_steps=max_steps,
            log_every_s=log_every_s,
            episode_dir=episode_dir,
        )
    settings = settings or A3CSettings()
    env = make_env(env_id, env_kwargs)
    expected = ModelSpec.from_spaces(env.observation_space, env.action_space)
    learner = LearnerClient(
        ctx.session,
        ctx.keys,
        ctx.actor_id,
        ctx.kind,
        same_shape_check(expected),
        learner_settings,
        stop=ctx.stop,
    )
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
                    ctx.actor_id,
                    counters["env_steps"],
                    counters["episodes"],
                    mean,
                    learner.version,
                    learner.sent,
                    learner.dropped,
                    adder.sent_transitions,
                )
    finally:
        adder.close()
        learner.close()
        env.close()
    counters.update(
        pushed=learner.sent,
        dropped=learner.dropped,
        transitions=adder.sent_transitions,
        mean_return=float(np.mean(recent)) if recent else None,
    )
    return counters


def deterministic_check(expected: ModelSpec) -> Callable[[ModelSpec], str | None]:
    """The learner must publish a deterministic policy with this env's inputs and outputs."""
    same = same_shape_check(expected)

    def check(spec: ModelSpec) -> str | None:
        if spec.policy != "deterministic":
            return f"policy: learner {spec.policy!r}, an exploring actor needs 'deterministic'"
        return same(spec)

    return check


def run_exploring_actor(
    ctx: ActorContext,
    env_id: str,
    exploration: ExplorationSettings,
    *,
    env_kwargs: dict[str, Any] | None = None,
    seed: int | None = None,
    learner_settings: LearnerClientSettings | None = None,
    clients: BusClientSettings | None = None,
    max_steps: int | None = None,
    log_every_s: float = 10.0,
    weights_every: int = 50,
    episode_dir: Path | None = None,
) -> dict[str, Any]:
    """Act with ``mu(s) + noise``, stream every transition, send no gradients; with
    ``episode_dir`` (the run directory), log each episode's metrics there
    (:class:`~seasnake.services.actors.episode_log.EpisodeLog`)."""
    env = make_env(env_id, env_kwargs)
    try:  # a Dict observation (the camera) is refused before joining the bus
        flat_observation_dim(env.observation_space, "an exploring actor (DDPG/TD3 from replay)")
    except ValueError:
        env.close()
        raise
    space = env.action_space
    low = np.asarray(space.low, np.float32)
    high = np.asarray(space.high, np.float32)
    expected = ModelSpec.from_spaces(env.observation_space, space)
    learner = LearnerClient(
        ctx.session,
        ctx.keys,
        ctx.actor_id,
        ctx.kind,
        deterministic_check(expected),
        learner_settings,
        stop=ctx.stop,
    )
    adder = ReplayAdder(ctx.session, ctx.keys, ctx.actor_id, ctx.kind, env_id, clients)
    rng = np.random.default_rng(seed)
    space.seed(None if seed is None else seed + 1)
    noise = exploration.make_noise(low.size, rng)
    counters: dict[str, Any] = {
        "env_steps": 0,
        "episodes": 0,
        "gradients": 0,
        "successes": 0,
        "paced_waits": 0,
    }
    recent: deque[float] = deque(maxlen=20)
    episodes = EpisodeLog(episode_dir, ctx.actor_id) if episode_dir is not None else None
    try:
        if not learner.wait_ready():
            return counters
        log.info("%s: exploring %s with weights v%d", ctx.actor_id, env_id, learner.version)
        obs, _ = env.reset(seed=seed)
        episode_return, episode_start, last_log = 0.0, 0, time.monotonic()
        while not ctx.stop.is_set() and (max_steps is None or counters["env_steps"] < max_steps):
            pace = exploration.max_steps_per_update
            if pace is not None:  # stay within pace x the learner's updates (see settings)
                if counters["env_steps"] > exploration.random_steps + pace * learner.version:
                    adder.flush()  # the learner may be waiting for exactly these transitions
                while (
                    counters["env_steps"] > exploration.random_steps + pace * learner.version
                    and not ctx.stop.is_set()
                ):
                    counters["paced_waits"] += 1
                    ctx.stop.wait(0.02)
                    learner.update()
            if counters["env_steps"] < exploration.random_steps:
                action = space.sample()
            else:
                assert learner.model is not None
                action = exploring_action(learner.model, obs, noise, low, high)
            next_obs, reward, terminated, truncated, info = env.step(action)
            counters["env_steps"] += 1
            episode_return += float(reward)
            adder.add(obs, action, float(reward), next_obs, terminated, truncated)
            obs = next_obs
            if terminated or truncated:
                recent.append(episode_return)
                counters["episodes"] += 1
                counters["successes"] += int(bool(info.get("is_success", False)))
                if episodes is not None:  # success: the episode ended by arriving
                    episodes.record(
                        env_steps=counters["env_steps"],
                        episode_return=episode_return,
                        length=counters["env_steps"] - episode_start,
                        success=bool(terminated),
                        version=learner.version,
                    )
                episode_return, episode_start = 0.0, counters["env_steps"]
                obs, _ = env.reset()
                noise.reset()
                learner.update()
            elif counters["env_steps"] % weights_every == 0:
                learner.update()
            if time.monotonic() - last_log > log_every_s:
                last_log = time.monotonic()
                mean = float(np.mean(recent)) if recent else float("nan")
                log.info(
                    "%s: steps %d episodes %d mean return %.2f weights v%d transitions sent %d",
                    ctx.actor_id,
                    counters["env_steps"],
                    counters["episodes"],
                    mean,
                    learner.version,
                    adder.sent_transitions,
                )
    finally:
        if episodes is not None:
            episodes.close()
        adder.close()
        learner.close()
        env.close()
    counters.update(
        transitions=adder.sent_transitions,
        weights_version=learner.version,
        mean_return=float(np.mean(recent)) if recent else None,
    )
    return counters

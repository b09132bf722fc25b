"""DDPG/TD3 in one process (CleanRL's form): env, exploration, buffer, update, evaluation.

The reference loop the replay learner is checked against: the same :class:`DDPGAgent` update
and :class:`ExplorationSettings` behaviour, with an in-process :class:`ReplayBuffer` instead of
the replay server. ``train_local`` also gives the evaluation used by every comparison
(``evaluate``: deterministic policy, fixed seeds, mean return and success rate).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from seasnake.common.envs import make_env
from seasnake.common.exploration import ExplorationSettings, exploring_action
from seasnake.common.flat_observation import flat_observation_dim
from seasnake.services.learner.ddpg import (
    DDPGAgent,
    DDPGSettings,
    ReplayBuffer,
    check_batch,
)

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class Evaluation:
    """A policy's score on fixed evaluation seeds."""

    mean_return: float
    std_return: float
    success_rate: float | None  # None when the env reports no ``is_success``
    episodes: int


def evaluate(policy: Policy, env_id: str, seeds: list[int], **env_kwargs: Any) -> Evaluation:
    """Run the deterministic ``policy`` for one episode per seed."""
    env = make_env(env_id, env_kwargs)
    returns, successes = [], []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            total, done, info = 0.0, False, {}
            while not done:
                obs, reward, terminated, truncated, info = env.step(policy(obs))
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
            if "is_success" in info:
                successes.append(bool(info["is_success"]))
    finally:
        env.close()
    return Evaluation(
        mean_return=float(np.mean(returns)),
        std_return=float(np.std(returns)),
        success_rate=float(np.mean(successes)) if successes else None,
        episodes=len(seeds),
    )


#: Evaluation seeds, fixed before any training and disjoint from the training seeds.
EVAL_SEEDS = list(range(10_000, 10_010))


def train_local(
    env_id: str,
    total_steps: int,
    settings: DDPGSettings | None = None,
    exploration: ExplorationSettings | None = None,
    seed: int = 0,
    learning_starts: int = 1000,
    buffer_size: int = 1_000_000,
    eval_every: int = 5000,
    eval_seeds: list[int] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    log: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[DDPGAgent, list[dict[str, Any]]]:
    """Train for ``total_steps`` env steps (one update per step after ``learning_starts``);
    return the agent and the curve (one point per ``eval_every`` steps)."""
    settings = settings or DDPGSettings()
    exploration = exploration or ExplorationSettings()
    env_kwargs = env_kwargs or {}
    eval_seeds = eval_seeds or EVAL_SEEDS
    env = make_env(env_id, env_kwargs)
    space = env.action_space
    low, high = space.low.astype(np.float32), space.high.astype(np.float32)
    try:
        obs_dim = flat_observation_dim(env.observation_space, "train_local (DDPG/TD3)")
    except ValueError:
        env.close()
        raise
    agent = DDPGAgent(obs_dim, low, high, settings, seed=seed)
    buffer = ReplayBuffer(obs_dim, low.size, min(buffer_size, total_steps), seed=seed)
    rng = np.random.default_rng(seed)
    space.seed(seed)
    noise = exploration.make_noise(low.size, rng)
    curve: list[dict[str, Any]] = []
    obs, _ = env.reset(seed=seed)
    started = time.monotonic()
    losses: dict[str, float] = {}
    episode_return, recent = 0.0, []
    for step in range(1, total_steps + 1):
        if step <= exploration.random_steps:
            action = space.sample()
        else:
            action = exploring_action(agent.actor, obs, noise, low, high)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        buffer.add(obs, action, float(reward), next_obs, terminated)
        episode_return += float(reward)
        obs = next_obs
        if terminated or truncated:
            recent.append(episode_return)
            episode_return = 0.0
            obs, _ = env.reset()
            noise.reset()
        if step > learning_starts:
            batch = check_batch(buffer.sample_arrays(settings.batch_size), obs_dim, low, high)
            losses = agent.update(batch)
        if step % eval_every == 0 or step == total_steps:
            score = evaluate(agent.actor.act, env_id, eval_seeds, **env_kwargs)
            point = {
                "env_steps": step,
                "updates": agent.updates,
                "wall_s": time.monotonic() - started,
                "train_return": float(np.mean(recent[-10:])) if recent else None,
                **asdict(score),
                **{f"loss_{k}": v for k, v in losses.items()},
            }
            curve.append(point)
            if log is not None:
                log(point)
    env.close()
    return agent, curve

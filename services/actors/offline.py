"""``offline`` actor: the paper's training. It samples 89-step trial episodes of its window from
the replay server and pushes A3C gradients computed on them.

The episodes' actions are the logged controllers', so this is off-policy learning. The paper
applied its on-policy A3C gradient to them anyway; that diverged here (``docs/results.md``), so
the worker uses ``A3CSettings.offline_policy_loss`` (advantage-weighted regression by default)
and, as an 89-step cut is not a termination, lambda-returns bootstrapped from V at each
episode's last state (``offline_lambda``; ``None`` is the paper's return to the cut).
"""

from __future__ import annotations

import logging
from collections import Counter
from typing import Any, Literal

import numpy as np
import zenoh

from seasnake.common.codec import FrameError, require
from seasnake.common.messages.replay import EpisodeRequest
from seasnake.common.model import ActorCritic, window_policy_spec
from seasnake.common.window_mdp import (
    DEFAULT_LABELS,
    DEFAULT_REWARD,
    EPISODE_LENGTH,
    N_ACTIONS,
    STATE_SIZE,
    LabelKind,
    RewardKind,
)
from seasnake.services.actors.a3c import (
    compute_gradient,
    discounted_returns,
    lambda_returns,
    state_values,
)
from seasnake.services.actors.loop import ActorLoop
from seasnake.services.actors.runtime import ActorContext
from seasnake.services.actors.settings import A3CSettings, BusClientSettings
from seasnake.services.learner.client import (
    LearnerClient,
    LearnerClientSettings,
    same_shape_check,
)
from seasnake.services.replay.client import ReplayClient, ReplayUnavailable

log = logging.getLogger("seasnake.actors.offline")


def episode_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted returns of K complete episodes ``rewards (K, L)`` -> ``(K, L)``."""
    per_column = discounted_returns(rewards.T, np.zeros(len(rewards)), gamma)
    return per_column.T


def logged_batch(
    model: ActorCritic,
    states: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    settings: A3CSettings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(obs, actions, returns)`` to learn from K logged episodes ``states (K, L, 7)``,
    ``actions, rewards (K, L)``: with ``offline_lambda`` the last step only bootstraps (the
    batch has L-1 steps per episode), else the paper's return to the episode's end."""
    rewards = np.asarray(rewards, dtype=np.float64)
    if settings.offline_lambda is None or states.shape[1] < 2:
        return states, actions, episode_returns(rewards, settings.gamma)
    values = state_values(model, states).reshape(rewards.shape)
    returns = lambda_returns(rewards, values, settings.gamma, settings.offline_lambda)
    return states[:, :-1], actions[:, :-1], returns


def run_offline(
    ctx: ActorContext,
    window: int | None,
    *,
    episodes_per_gradient: int = 6,
    length: int = EPISODE_LENGTH,
    source: Literal["hardware", "sim"] | None = None,
    seed: int | None = None,
    settings: A3CSettings | None = None,
    clients: BusClientSettings | None = None,
    learner_settings: LearnerClientSettings | None = None,
    max_gradients: int | None = None,
    log_every_s: float = 10.0,
    reward: RewardKind = DEFAULT_REWARD,
    labels: LabelKind = DEFAULT_LABELS,
) -> dict[str, Any]:
    """Learn from replayed trial episodes until stopped; return the counters.

    Sampling is fast, so the learner client's flow control (``max_ahead``) is what keeps the
    worker from flooding the learner with gradients on old weights."""
    settings = (settings or A3CSettings()).for_logged_data()
    clients = clients or BusClientSettings()
    learner = LearnerClient(
        ctx.session, ctx.keys, ctx.actor_id, ctx.kind, same_shape_check(window_policy_spec()),
        learner_settings, stop=ctx.stop,
    )  # fmt: skip
    replay = ReplayClient(ctx.session, ctx.keys, timeout=clients.weights_timeout_s)
    rng = np.random.default_rng(seed)
    errors: Counter[str] = Counter()
    loop = ActorLoop(ctx, log, counters=("gradients", "episodes"), log_every_s=log_every_s)
    loop.status = lambda: (
        f"gradients {loop.counters['gradients']} episodes {loop.counters['episodes']} weights "
        f"v{learner.version} errors {dict(errors)}"
    )
    loop.on_exit(learner.close)
    backoff = loop.backoff(clients.backoff_initial_s, clients.backoff_max_s)

    def learn() -> bool:
        """One batch of episodes from replay, one gradient pushed; ``False``: stopped."""
        request = EpisodeRequest(
            count=episodes_per_gradient, length=length, window=window, source=source,
            seed=int(rng.integers(2**31)), reward=reward, labels=labels,
        )  # fmt: skip
        problem = ""
        try:
            batch, arrays = replay.sample_episodes(request)
            if batch.error:
                problem = "replay_error"
                log.warning("%s: replay: %s", ctx.actor_id, batch.error)
            else:
                states = require(arrays, "states", shape=(None, length, STATE_SIZE), finite=True)
                actions = require(arrays, "actions", dtype="<i8", shape=(len(states), length))
                rewards = require(arrays, "rewards", shape=(len(states), length), finite=True)
                if len(states) == 0 or actions.min() < 0 or actions.max() >= N_ACTIONS:
                    raise FrameError(
                        "bad_array", f"empty batch or action outside 0..{N_ACTIONS - 1}"
                    )
        except ReplayUnavailable:
            problem = "replay_away"
        except FrameError as exc:
            problem = f"bad_reply_{exc.reason}"
            log.warning("%s: bad episode reply: %s", ctx.actor_id, exc)
        except zenoh.ZError as exc:
            problem = "get_failed"
            log.warning("%s: episode get failed: %s", ctx.actor_id, exc)
        if problem:
            errors[problem] += 1
            return not backoff.wait()
        backoff.reset()
        model = learner.before_gradient()
        obs, logged, returns = logged_batch(model, states, actions, rewards, settings)
        grad, stats = compute_gradient(model, obs, logged, returns, settings)
        learner.push(
            grad, env_steps=int(states.shape[0] * length),
            episode_returns=np.asarray(rewards).sum(axis=1).tolist(), stats=stats,
        )  # fmt: skip
        loop.counters["gradients"] += 1
        loop.counters["episodes"] += len(states)
        return learner.wait_for_learner()

    with loop:
        if learner.wait_ready():
            loop.run(learn, loop.at_most(max_gradients, "gradients"))
    return loop.result(errors=dict(errors), pushed=learner.sent)

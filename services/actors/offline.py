"""``offline`` actor: the paper's training. It samples 89-step trial episodes of its window from
the replay server and pushes A3C gradients computed on them.

As in the paper this is off-policy: the episodes' actions are the logged controller's, and the
gradient is the on-policy A3C one applied to them anyway (no importance weights). Each episode
ends at its last step (``done`` at t = L-1), so its returns need no bootstrap.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from typing import Any, Literal

import numpy as np
import zenoh

from common.codec import FrameError, decode, encode, require
from common.messages.replay import EpisodeBatch, EpisodeRequest
from common.model import window_policy_spec
from services.actors.a3c import discounted_returns
from services.actors.runtime import ActorContext
from services.actors.settings import A3CSettings, BusClientSettings
from services.actors.worker import A3CWorker, same_shape_check

log = logging.getLogger("seasnake.actors.offline")


def episode_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted returns of K complete episodes ``rewards (K, L)`` -> ``(K, L)``."""
    per_column = discounted_returns(rewards.T, np.zeros(len(rewards)), gamma)
    return per_column.T


def sample_episodes(
    session: zenoh.Session, key: str, request: EpisodeRequest, timeout: float
) -> tuple[EpisodeBatch, dict[str, np.ndarray]] | None:
    """One EpisodeRequest to the replay server; ``None`` if nothing answered in time."""
    for reply in session.get(key, payload=encode(request), timeout=timeout):
        if reply.ok is None:
            continue
        return decode(reply.ok.payload.to_bytes(), EpisodeBatch)
    return None


def run_offline(
    ctx: ActorContext,
    window: int | None,
    *,
    episodes_per_gradient: int = 1,
    length: int = 89,
    source: Literal["hardware", "sim"] | None = None,
    seed: int | None = None,
    settings: A3CSettings | None = None,
    clients: BusClientSettings | None = None,
    max_gradients: int | None = None,
    max_ahead: int | None = 2,
    log_every_s: float = 10.0,
) -> dict[str, Any]:
    """Learn from replayed trial episodes until stopped; return the counters.

    Sampling is fast, so by default the worker waits for the learner's next version after two
    gradients on the same weights (``max_ahead``) instead of flooding it with stale ones."""
    settings = settings or A3CSettings()
    clients = clients or BusClientSettings()
    worker = A3CWorker(
        ctx, same_shape_check(window_policy_spec()), settings, clients, max_ahead=max_ahead
    )
    rng = np.random.default_rng(seed)
    errors: Counter[str] = Counter()
    counters: dict[str, Any] = {"gradients": 0, "episodes": 0}
    delay = clients.backoff_initial_s
    last_log = time.monotonic()
    try:
        if not worker.wait_ready():
            return counters
        while not ctx.stop.is_set():
            if max_gradients is not None and counters["gradients"] >= max_gradients:
                break
            request = EpisodeRequest(
                count=episodes_per_gradient,
                length=length,
                window=window,
                source=source,
                seed=int(rng.integers(2**31)),
            )
            problem = ""
            try:
                answer = sample_episodes(
                    ctx.session, ctx.keys.replay_sample_episodes, request, clients.weights_timeout_s
                )
                if answer is None:
                    problem = "replay_away"
                else:
                    batch, arrays = answer
                    if batch.error:
                        problem = "replay_error"
                        log.warning("%s: replay: %s", ctx.actor_id, batch.error)
                    else:
                        states = require(arrays, "states", shape=(None, length, 7), finite=True)
                        actions = require(
                            arrays, "actions", dtype="<i8", shape=(len(states), length)
                        )
                        rewards = require(
                            arrays, "rewards", shape=(len(states), length), finite=True
                        )
                        if len(states) == 0 or actions.min() < 0 or actions.max() > 8:
                            raise FrameError("bad_array", "empty batch or action outside 0..8")
            except FrameError as exc:
                problem = f"bad_reply_{exc.reason}"
                log.warning("%s: bad episode reply: %s", ctx.actor_id, exc)
            except zenoh.ZError as exc:
                problem = "get_failed"
                log.warning("%s: episode get failed: %s", ctx.actor_id, exc)
            if problem:
                errors[problem] += 1
                if ctx.stop.wait(delay):
                    break
                delay = min(delay * 2, clients.backoff_max_s)
                continue
            delay = clients.backoff_initial_s
            returns = episode_returns(np.asarray(rewards, dtype=np.float64), settings.gamma)
            worker.learn(
                states,
                actions,
                returns,
                env_steps=int(states.shape[0] * length),
                episode_returns=np.asarray(rewards).sum(axis=1).tolist(),
            )
            counters["gradients"] += 1
            counters["episodes"] += len(states)
            if not worker.wait_for_learner():
                break
            if time.monotonic() - last_log > log_every_s:
                last_log = time.monotonic()
                log.info(
                    "%s: gradients %d episodes %d weights v%d errors %s",
                    ctx.actor_id, counters["gradients"], counters["episodes"], worker.version,
                    dict(errors),
                )  # fmt: skip
    finally:
        worker.close()
    counters.update(errors=dict(errors), pushed=worker.pusher.sent)
    return counters

"""PPO for the six window agents of ``SnakeWindows-v0``, in one process (CleanRL's form).

Why not the paper's A3C: online A3C from the offline policy made it worse (issue 23: value
loss 6-80, 77 % of gradients clipped). What a window policy can gain here is a longer wave
(O near 8 instead of 3 pi: 16.7 % fewer cycles/m on the development pool, docs/results.md),
reached only by about 120 consecutive "decrease O" increments. One increment's effect is lost
in the pegs' noise unless a critic carries it, so the choices here are about the critic:

- **Body critic**: the windows share one reward, so the value of a body state is the mean of
  the per-window values, ``V(s) = mean_j v(s_j)`` (the network's own critic head; the
  checkpoint stays a plain window policy). The advantage of a body step is shared by its
  windows; each window's probability ratio is clipped separately (as in multi-agent PPO).
- **Critic warm-up**: ``critic_warmup_iterations`` value-only updates on the policy's own
  returns before any policy step (an offline start's critic was trained on other returns).
- **Exploring starts**: a training episode may start every window's desired shape at a random
  (A, O) (``start_frequency`` / ``start_amplitude`` ranges), so the critic sees the value of
  shapes the current policy does not reach yet. Evaluation always starts at the nominal shape.
- **Arena groups** (``group_size``): an iteration's episodes come in groups that share the
  arena and the start and differ only in the policy's draws. With ``advantage="group"`` a
  step's advantage is its return to go minus the mean of the other group members' returns
  to go at the same step: the arena's luck, which no window state predicts (the critic's
  explained variance stayed near 0 on the first run), cancels, and what is left is what the
  actions did. ``advantage="gae"`` is the critic's estimate (kept for the comparison).
- A gamma of 0.995 (200 steps, about one gait cycle of 178 steps), GAE, advantage
  normalisation, a clipped ratio, gradient norms clipped per network, and an early stop of the
  epochs when the approximate KL passes ``target_kl``.

Rollouts run in a pool of worker processes, each a whole 15-s episode with a numpy copy of
the actor; the update runs here. Every iteration appends a JSON line to ``progress.jsonl`` and
writes a learner checkpoint (``seasnake eval --policy`` scores it); a run resumes from its
newest checkpoint. Validation, greedy and sampled, on ``validation_seed``'s arrays (never an
evaluation set's) picks ``best.pt`` by ``select_by``: sampled by default, because the greedy
choice of a policy that is still far from deterministic (entropy 1.8-1.9 of ln 9 = 2.2 after
150 iterations) is an integrator's bang-bang: a small change of the logits flips the argmax and
the shape drifts to a bound. On the second seed's checkpoint of iteration 20 the 10 arrays gave
3.82 greedy and 2.80 sampled (docs/results.md).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, Field
from torch import nn

from seasnake.common.checkpoints import (
    checkpoint_name,
    latest_checkpoint,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from seasnake.common.evaluation import evaluation_seeds
from seasnake.common.model import ActorCritic, ModelSpec, window_policy_spec
from seasnake.common.process_pool import worker_pool
from seasnake.common.window_mdp import cycles_per_metre

#: The project's development pool (docs/results.md): validation arrays come from it.
VALIDATION_SEED = 4242


class PPOSettings(BaseModel):
    """Every choice of the algorithm, named and defaulted."""

    iterations: int = Field(default=200, ge=1)
    episodes_per_iteration: int = Field(default=8, ge=1)
    episode_seconds: float = Field(default=15.0, gt=0)
    workers: int = Field(default=2, ge=1)
    gamma: float = Field(default=0.995, ge=0, le=1)
    gae_lambda: float = Field(default=0.95, ge=0, le=1)
    clip: float = Field(default=0.2, gt=0)
    epochs: int = Field(default=8, ge=1)
    minibatch_steps: int = Field(default=512, ge=1, description="body steps per minibatch")
    learning_rate: float = Field(default=1e-3, gt=0)
    entropy_coef: float = Field(default=0.003, ge=0)
    value_coef: float = Field(default=0.5, gt=0)
    max_grad_norm: float = Field(default=0.5, gt=0)
    target_kl: float | None = Field(default=0.02, gt=0)
    critic_warmup_iterations: int = Field(default=5, ge=0)
    advantage: Literal["group", "gae"] = "group"
    group_size: int = Field(default=4, ge=1, description="episodes sharing arena and start")
    start_amplitude: tuple[float, float] | None = Field(default=(1.2, 2.0))
    start_frequency: tuple[float, float] | None = Field(default=(7.0, 10.0))
    validate_every: int = Field(default=10, ge=1)
    validation_arrays: int = Field(default=10, ge=1)
    validation_seed: int = VALIDATION_SEED
    select_by: Literal["greedy", "sampled"] = "sampled"
    seed: int = 0


# ----------------------------------------------------------------------------- rollouts

_ENV: Any = None  # one environment per worker process, reused across episodes


def _env(seconds: float) -> Any:
    global _ENV
    from seasnake.common.envs.snake_windows import SnakeWindowsEnv

    if _ENV is None or _ENV.episode_steps != max(1, round(seconds / _ENV.params.dt)):
        _ENV = SnakeWindowsEnv(episode_seconds=seconds)
    return _ENV


def run_episode(job: dict[str, Any]) -> dict[str, Any]:
    """One episode of the actor whose weights ``job`` carries (worker-process entry): the
    window states, actions, rewards, the final observation and the run's cycles/m."""
    from seasnake.common.numpy_policy import NumpyActor

    torch.set_num_threads(1)
    model = ActorCritic(ModelSpec.model_validate(job["spec"]))
    model.load_flat_params(job["params"])
    actor = NumpyActor(model, np.random.default_rng(job["action_seed"]))
    env = _env(job["seconds"])
    options: dict[str, Any] = {"arena_seed": job["arena_seed"]}
    if job.get("start_shape") is not None:
        options["start_shape"] = job["start_shape"]
    obs, info = env.reset(options=options)
    states, actions, rewards, positions = [], [], [], [info["position"]]
    done = terminated = False
    while not done:
        action = actor.act(obs, greedy=job["greedy"])
        states.append(obs)
        actions.append(action)
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        positions.append(info["position"])
        done = terminated or truncated
    window_states = np.asarray(states, dtype=np.float32)
    return {
        "states": window_states,
        "actions": np.asarray(actions, dtype=np.int64),
        "rewards": np.asarray(rewards, dtype=np.float32),
        "final_state": np.asarray(obs, dtype=np.float32),
        "terminated": bool(terminated),
        "cycles_per_m": cycles_per_metre(np.asarray(positions[:-1])),
        "mean_frequency": float(window_states[:, :, 2].mean()),
        "mean_amplitude": float(window_states[:, :, 1].mean()),
    }


# ----------------------------------------------------------------------------- the update


def body_values(model: ActorCritic, states: torch.Tensor) -> torch.Tensor:
    """``V(s) = mean_j v(s_j)`` of ``(..., rows, 7)`` window states."""
    return model.critic(model.standardise(states)).squeeze(-1).mean(-1)


def gae(
    rewards: np.ndarray, values: np.ndarray, last_value: float, gamma: float, lam: float
) -> np.ndarray:
    """Generalised advantage estimates of one episode (``last_value``: 0 when it terminated,
    the critic's value of the final state when it was truncated)."""
    advantages = np.zeros_like(values)
    following, running = last_value, 0.0
    for t in range(len(rewards) - 1, -1, -1):
        delta = rewards[t] + gamma * following - values[t]
        running = delta + gamma * lam * running
        advantages[t] = running
        following = values[t]
    return advantages


def returns_to_go(rewards: np.ndarray, last_value: float, gamma: float) -> np.ndarray:
    """Discounted returns of one episode from each step (bootstrapped with ``last_value``)."""
    returns = np.zeros(len(rewards), dtype=np.float64)
    running = last_value
    for t in range(len(rewards) - 1, -1, -1):
        running = rewards[t] + gamma * running
        returns[t] = running
    return returns


def group_advantages(returns: list[np.ndarray]) -> list[np.ndarray]:
    """Each episode's returns minus the mean of the other group members' at the same step
    (leave-one-out; steps past a shorter member's end use the members still running, and a
    step no other member reached has no comparison: advantage 0)."""
    if len(returns) == 1:
        return [r - r.mean() for r in returns]
    length = max(len(r) for r in returns)
    table = np.full((len(returns), length), np.nan)
    for k, r in enumerate(returns):
        table[k, : len(r)] = r
    present = np.isfinite(table)
    total, count = np.where(present, table, 0.0).sum(0), present.sum(0)
    out = []
    for r in returns:
        n = len(r)
        others = count[:n] - 1
        baseline = np.where(others > 0, (total[:n] - r) / np.maximum(others, 1), r)
        out.append(r - baseline)
    return out


def update(
    model: ActorCritic,
    optimizer: torch.optim.Optimizer,
    episodes: list[dict[str, Any]],
    settings: PPOSettings,
    policy_step: bool,
    generator: torch.Generator,
) -> dict[str, float]:
    """PPO epochs on one iteration's episodes (value-only when ``policy_step`` is False)."""
    states_list, actions_list, advantages_list, returns_list = [], [], [], []
    discounted: list[np.ndarray] = []
    with torch.no_grad():
        for episode in episodes:
            states = torch.as_tensor(episode["states"])
            episode_values = body_values(model, states).numpy()
            last = 0.0
            if not episode["terminated"]:
                last = float(body_values(model, torch.as_tensor(episode["final_state"])))
            episode_advantages = gae(
                episode["rewards"], episode_values, last, settings.gamma, settings.gae_lambda
            )
            discounted.append(returns_to_go(episode["rewards"], last, settings.gamma))
            states_list.append(states)
            actions_list.append(torch.as_tensor(episode["actions"]))
            advantages_list.append(torch.as_tensor(episode_advantages))
            returns_list.append(torch.as_tensor(episode_advantages + episode_values))
        if settings.advantage == "group":
            size = settings.group_size
            grouped = [
                a
                for g in range(0, len(discounted), size)
                for a in group_advantages(discounted[g : g + size])
            ]
            advantages_list = [torch.as_tensor(a, dtype=torch.float32) for a in grouped]
        states = torch.cat(states_list)
        actions = torch.cat(actions_list)
        advantages = torch.cat(advantages_list)
        returns = torch.cat(returns_list)
        dist, _ = model(states)
        old_logp = dist.log_prob(actions)  # (steps, rows)
        old_values = body_values(model, states)
    norm_adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    steps = len(states)
    stats: dict[str, list[float]] = {
        k: [] for k in ("value_loss", "clipped", "kl", "entropy", "grad_clipped")
    }
    actor_params, critic_params = list(model.actor.parameters()), list(model.critic.parameters())
    stopped_early = False
    for _ in range(settings.epochs):
        order = torch.randperm(steps, generator=generator)
        for start in range(0, steps, settings.minibatch_steps):
            index = order[start : start + settings.minibatch_steps]
            dist, _ = model(states[index])
            predicted = body_values(model, states[index])
            value_loss = 0.5 * ((predicted - returns[index]) ** 2).mean()
            loss = settings.value_coef * value_loss
            logp = dist.log_prob(actions[index])
            log_ratio = logp - old_logp[index]
            ratio = log_ratio.exp()
            with torch.no_grad():
                kl = float(((ratio - 1) - log_ratio).mean())
                clipped = float(((ratio - 1).abs() > settings.clip).float().mean())
            entropy = dist.entropy().mean()
            if policy_step:
                adv = norm_adv[index].unsqueeze(-1)  # the body step's advantage, per window
                surrogate = torch.min(
                    ratio * adv, ratio.clamp(1 - settings.clip, 1 + settings.clip) * adv
                )
                loss = loss - surrogate.mean() - settings.entropy_coef * entropy
            optimizer.zero_grad()
            loss.backward()
            actor_norm = nn.utils.clip_grad_norm_(actor_params, settings.max_grad_norm)
            critic_norm = nn.utils.clip_grad_norm_(critic_params, settings.max_grad_norm)
            norm = float(actor_norm) if policy_step else float(critic_norm)
            optimizer.step()
            stats["value_loss"].append(value_loss.item())
            stats["clipped"].append(clipped)
            stats["kl"].append(kl)
            stats["entropy"].append(entropy.item())
            stats["grad_clipped"].append(float(norm > settings.max_grad_norm))
        if policy_step and settings.target_kl is not None and stats["kl"][-1] > settings.target_kl:
            stopped_early = True
            break
    variance = float(returns.var())
    explained = 1 - float((returns - old_values).var()) / variance if variance > 0 else math.nan
    return {
        **{k: float(np.mean(v)) for k, v in stats.items()},
        "explained_variance": explained,
        "return_variance": variance,
        "stopped_early": float(stopped_early),
    }


# ----------------------------------------------------------------------------- the loop


def _episode_jobs(
    model: ActorCritic, settings: PPOSettings, iteration: int
) -> list[dict[str, Any]]:
    rng = np.random.default_rng([settings.seed, iteration, 0x9905])
    spec, params = model.spec.model_dump(mode="json"), model.flat_params()
    jobs = []
    for k in range(settings.episodes_per_iteration):
        if k % settings.group_size == 0:  # a new group: its arena and start
            arena_seed = int(rng.integers(2**31 - 1))
            start_shape = None
            if settings.start_frequency is not None or settings.start_amplitude is not None:
                a_range = settings.start_amplitude or (math.pi / 2, math.pi / 2)
                o_range = settings.start_frequency or (3 * math.pi, 3 * math.pi)
                start_shape = (float(rng.uniform(*a_range)), float(rng.uniform(*o_range)))
        jobs.append({
            "spec": spec, "params": params, "seconds": settings.episode_seconds,
            "arena_seed": arena_seed, "action_seed": int(rng.integers(2**63)),
            "start_shape": start_shape, "greedy": False,
        })  # fmt: skip
    return jobs


def _validation_jobs(
    model: ActorCritic, settings: PPOSettings, greedy: bool
) -> list[dict[str, Any]]:
    """The validation arrays from the nominal start; sampled runs draw from a seed fixed per
    array, so that two checkpoints are compared on the same draws."""
    spec, params = model.spec.model_dump(mode="json"), model.flat_params()
    seeds = evaluation_seeds(settings.validation_seed, settings.validation_arrays)
    return [
        {"spec": spec, "params": params, "seconds": 15.0, "arena_seed": s, "action_seed": s,
         "start_shape": None, "greedy": greedy}
        for s in seeds
    ]  # fmt: skip


def _validate(pool: Any, model: ActorCritic, settings: PPOSettings) -> dict[str, float]:
    """Mean, median and mean spatial frequency of greedy and of sampled validation runs."""
    row: dict[str, float] = {}
    for mode, greedy in (("", True), ("_sampled", False)):
        runs = pool.map(run_episode, _validation_jobs(model, settings, greedy), 1)
        scores = [r["cycles_per_m"] for r in runs]
        row[f"validation{mode}_mean"] = float(np.mean(scores))
        row[f"validation{mode}_median"] = float(np.median(scores))
        row[f"validation{mode}_frequency"] = float(np.mean([r["mean_frequency"] for r in runs]))
    return row


def train(
    settings: PPOSettings,
    out: Path,
    start: ActorCritic | None = None,
    log: Callable[[str], None] = print,
) -> ActorCritic:
    """Train (or resume from ``out``'s newest checkpoint) and return the final policy."""
    out.mkdir(parents=True, exist_ok=True)
    checkpoints = out / "checkpoints"
    resumed = latest_checkpoint(checkpoints)
    counters: dict[str, Any] = {"iteration": 0, "best_validation": None}
    payload: dict[str, Any] = {}
    if resumed is not None:
        payload = load_checkpoint(resumed)
        loaded = model_from_checkpoint(payload)
        if not isinstance(loaded, ActorCritic):
            raise ValueError(f"{resumed}: not an actor-critic checkpoint")
        model = loaded
        counters.update(payload["counters"])
        log(f"resumed from {resumed} (iteration {counters['iteration']})")
    else:
        model = start if start is not None else ActorCritic(window_policy_spec())
        (out / "settings.json").write_text(settings.model_dump_json(indent=2))
    optimizer = torch.optim.Adam(model.parameters(), lr=settings.learning_rate, eps=1e-5)
    if payload.get("optimizer_state"):
        optimizer.load_state_dict(payload["optimizer_state"])
    torch.manual_seed(settings.seed)
    generator = torch.Generator().manual_seed(settings.seed + int(counters["iteration"]))
    progress = out / "progress.jsonl"
    with worker_pool(settings.workers) as pool:
        while counters["iteration"] < settings.iterations:
            iteration = int(counters["iteration"])
            began = time.monotonic()
            episodes = pool.map(run_episode, _episode_jobs(model, settings, iteration), 1)
            rolled = time.monotonic() - began
            policy_step = iteration >= settings.critic_warmup_iterations
            stats = update(model, optimizer, episodes, settings, policy_step, generator)
            row: dict[str, Any] = {
                "iteration": iteration + 1,
                "episodes": (iteration + 1) * settings.episodes_per_iteration,
                "policy_step": policy_step,
                "train_cycles_per_m": float(np.median([e["cycles_per_m"] for e in episodes])),
                "mean_frequency": float(np.mean([e["mean_frequency"] for e in episodes])),
                "mean_amplitude": float(np.mean([e["mean_amplitude"] for e in episodes])),
                "mean_reward": float(np.mean([e["rewards"].mean() for e in episodes])),
                **stats,
                "rollout_s": round(rolled, 2),
                "update_s": round(time.monotonic() - began - rolled, 2),
            }
            counters["iteration"] = iteration + 1
            if counters["iteration"] % settings.validate_every == 0:
                row.update(_validate(pool, model, settings))
                score = row[
                    "validation_mean" if settings.select_by == "greedy"
                    else "validation_sampled_mean"
                ]  # fmt: skip
                best = counters["best_validation"]
                if best is None or score < best:
                    counters["best_validation"] = score
                    counters["best_iteration"] = counters["iteration"]
                    save_checkpoint(
                        out / "best.pt", model=model, optimizer=None,
                        version=counters["iteration"], counters=dict(counters),
                    )  # fmt: skip
            with progress.open("a") as handle:
                handle.write(json.dumps(row) + "\n")
            log(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}))
            save_checkpoint(
                checkpoints / checkpoint_name(counters["iteration"]), model=model,
                optimizer=optimizer, version=counters["iteration"], counters=dict(counters),
            )  # fmt: skip
            for old in sorted(checkpoints.glob("learner-*.pt"))[:-2]:
                old.unlink()
    return model

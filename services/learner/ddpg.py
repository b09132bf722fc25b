"""DDPG and TD3 from a batch of transitions: the replay learner's algorithm, top to bottom.

DDPG (Lillicrap et al. 2016): a deterministic actor ``mu(s)`` and a critic ``Q(s, a)``, trained
from uniformly sampled transitions::

    y        = r + gamma (1 - terminated) Q'(s', mu'(s'))          (target networks ', no grad)
    L_critic = mean (Q(s, a) - y)^2
    L_actor  = - mean Q(s, mu(s))
    theta'  <- tau theta + (1 - tau) theta'                         (soft target updates)

TD3 (Fujimoto et al. 2018) changes three things: twin critics and the smaller of their targets
(``min(Q1', Q2')``), target policy smoothing (``mu'(s') + clip(N(0, sigma), -c, c)``), and
delayed actor and target updates (every ``policy_delay`` critic updates).

This module knows nothing of the bus: :class:`DDPGAgent` takes a :class:`Batch` and returns its
losses, so the same loop runs in-process (``bench/bench_replay_learner.py``, the tests) and
behind the replay learner service. The defaults are the TD3 paper's (and CleanRL's): Adam 3e-4
for both networks, tau 0.005, batch 256, target noise 0.2 clipped at 0.5, policy delay 2 for
TD3 and 1 for DDPG; networks of two hidden ReLU layers (256 each; the seed's snake preset: 64).
Widths are tuples of any depth: the trajectory-tracking seed's actor is 500-1000-500 ReLU and its
critic 500-1000-500 with tanh on the last hidden layer (``critic_last_activation="tanh"``).
Only ``terminated`` stops bootstrapping: a time-limit truncation is not the end of the MDP.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, fields
from typing import Any, Literal

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from seasnake.common.deterministic_actor import DeterministicActor
from seasnake.common.messages.transition import TRANSITION, TransitionSchema
from seasnake.common.model import ModelSpec, mlp
from seasnake.services.learner.ddpg_settings import DDPGSettings


class Critic(nn.Module):
    """``Q(s, a)``: an MLP on the concatenated observation and action (ReLU hidden layers, the
    last one ``last_activation``)."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden: tuple[int, ...],
        last_activation: Literal["relu", "tanh"] = "relu",
    ) -> None:
        super().__init__()
        self.net = mlp([obs_dim + action_dim, *hidden, 1], last_hidden=last_activation)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=-1)).squeeze(-1)


@dataclass
class Batch:
    """Transitions as float32 tensors: obs (B, O), action (B, A), reward, terminated (B,)."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor

    def __len__(self) -> int:
        return int(self.reward.shape[0])

    def __getitem__(self, rows: slice) -> Batch:
        """The transitions ``rows`` of this batch (views, no copy)."""
        return Batch(**{field.name: getattr(self, field.name)[rows] for field in fields(self)})


class BadBatch(ValueError):
    """A batch the update must not see; ``reason`` is the counter it is rejected under."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def check_batch(
    arrays: dict[str, np.ndarray],
    obs_dim: int,
    low: np.ndarray,
    high: np.ndarray,
    slack: float = 1e-3,
    schema: TransitionSchema = TRANSITION,
) -> Batch:
    """Turn sampled arrays into a :class:`Batch`, or raise :class:`BadBatch` (``missing``,
    ``wrong_shape``, ``not_finite``, ``action_out_of_bounds``).

    The batch's fields are the schema's of the same names, of the schema's dtypes and shape
    rules: a field of the observation space ``(B, obs_dim)``, of the action space
    ``(B, action_dim)`` (multi-dimensional boxes flatten), any other ``(B,)``."""
    needed = [field.name for field in fields(Batch)]
    missing = [name for name in needed if name not in arrays or name not in schema.names]
    if missing:
        raise BadBatch("missing", f"no {', '.join(missing)} in the batch")
    first = np.asarray(arrays[needed[0]])
    n = int(first.shape[0]) if first.ndim else -1
    per_step = {"observation": (obs_dim,), "action": (int(np.asarray(low).size),), None: ()}
    out: dict[str, np.ndarray] = {}
    for name in needed:
        field = schema.field(name)
        shape = (n, *per_step[field.space])
        value = np.asarray(arrays[name])
        if field.space is not None and value.ndim > 2 and n >= 0:
            value = value.reshape(value.shape[0], -1)  # image-free multi-dim boxes flatten
        if n <= 0 or value.shape != shape:
            raise BadBatch("wrong_shape", f"{name} has shape {value.shape}, expected {shape}")
        if value.dtype.str not in field.dtypes:
            wanted = " or ".join(field.dtypes)
            raise BadBatch("wrong_shape", f"{name} has dtype {value.dtype}, expected {wanted}")
        value = value.astype(np.float32)
        if not np.isfinite(value).all():
            raise BadBatch("not_finite", f"{name} holds NaN or infinite values")
        out[name] = value
    if (out["action"] < low - slack).any() or (out["action"] > high + slack).any():
        raise BadBatch("action_out_of_bounds", "an action lies outside the action space")
    return Batch(**{k: torch.from_numpy(v) for k, v in out.items()})


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """``target <- tau source + (1 - tau) target``, parameter by parameter."""
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            t.mul_(1 - tau).add_(s, alpha=tau)


class DDPGAgent:
    """The networks, their targets and optimizers, and one update from a batch.

    Usage::

        agent = DDPGAgent(obs_dim, env.action_space.low, env.action_space.high, DDPGSettings())
        losses = agent.update(check_batch(arrays, obs_dim, low, high))
        params = agent.actor.flat_params()          # what the actors run
    """

    def __init__(
        self,
        obs_dim: int,
        low: np.ndarray,
        high: np.ndarray,
        settings: DDPGSettings | None = None,
        seed: int = 0,
    ) -> None:
        self.settings = s = settings or DDPGSettings()
        self.obs_dim = int(obs_dim)
        self.low = np.asarray(low, dtype=np.float32).ravel()
        self.high = np.asarray(high, dtype=np.float32).ravel()
        if self.low.shape != self.high.shape or not (self.high > self.low).all():
            raise ValueError("the action box needs finite low < high in every dimension")
        self.action_dim = int(self.low.size)
        torch.manual_seed(seed)
        self.spec = ModelSpec(
            obs_dim=self.obs_dim,
            action_kind="continuous",
            action_dim=self.action_dim,
            action_low=self.low.tolist(),
            action_high=self.high.tolist(),
            actor_hidden=s.actor_hidden,
            policy="deterministic",
        )
        self.actor = DeterministicActor(self.spec)
        self.critics = nn.ModuleList(
            [
                Critic(obs_dim, self.action_dim, s.critic_hidden, s.critic_last_activation)
                for _ in range(2 if s.twin else 1)
            ]
        )
        self.actor_target = copy.deepcopy(self.actor)
        self.critics_target = copy.deepcopy(self.critics)
        for p in (*self.actor_target.parameters(), *self.critics_target.parameters()):
            p.requires_grad_(False)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=s.actor_lr)
        self.critic_optimizer = torch.optim.Adam(self.critics.parameters(), lr=s.critic_lr)
        self.half_range = torch.as_tensor((self.high - self.low) / 2)
        # (critic updates, actor updates), replaced as one tuple: the status thread reads both
        # while update() runs in the learner's thread, and must never see one without the other
        self.counts: tuple[int, int] = (0, 0)
        self.last_losses: dict[str, float] = {"critic": float("nan"), "actor": float("nan")}

    # the update ------------------------------------------------------------------------------
    def target(self, batch: Batch) -> torch.Tensor:
        """``y = scale r + gamma (1 - terminated) min_i Q_i'(s', mu'(s') [+ clipped noise])``."""
        s = self.settings
        with torch.no_grad():
            next_action = self.actor_target(batch.next_obs)
            if s.twin:
                noise = torch.randn_like(next_action) * s.target_noise
                noise = noise.clamp(-s.noise_clip, s.noise_clip) * self.half_range
                low, high = self.actor.bias - self.actor.scale, self.actor.bias + self.actor.scale
                next_action = torch.max(torch.min(next_action + noise, high), low)
            q_next = torch.stack([q(batch.next_obs, next_action) for q in self.critics_target])
            q_next = q_next.min(dim=0).values
            return s.reward_scale * batch.reward + s.gamma * (1 - batch.terminated) * q_next

    def update(self, batch: Batch) -> dict[str, float]:
        """One critic step, and (every ``actor_every``) one actor step and target update."""
        s = self.settings
        y = self.target(batch)
        q_values = [q(batch.obs, batch.action) for q in self.critics]
        critic_loss = sum(F.mse_loss(q, y) for q in q_values)
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        if s.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(self.critics.parameters(), s.max_grad_norm)
        self.critic_optimizer.step()
        updates, actor_updates = self.counts
        due = (updates + 1) % s.actor_every == 0
        losses = {"critic": float(critic_loss.detach()), "q": float(q_values[0].detach().mean())}
        if due:
            actor_loss = -self.critics[0](batch.obs, self.actor(batch.obs)).mean()
            self.actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            if s.max_grad_norm is not None:
                nn.utils.clip_grad_norm_(self.actor.parameters(), s.max_grad_norm)
            self.actor_optimizer.step()
            soft_update(self.actor_target, self.actor, s.tau)
            soft_update(self.critics_target, self.critics, s.tau)
            losses["actor"] = float(actor_loss.detach())
        else:
            losses["actor"] = self.last_losses.get("actor", float("nan"))
        self.last_losses = losses
        self.counts = (updates + 1, actor_updates + int(due))
        return losses

    @property
    def updates(self) -> int:
        """Critic updates done."""
        return self.counts[0]

    @property
    def actor_updates(self) -> int:
        """Actor (and target) updates done: one per ``actor_every`` critic updates."""
        return self.counts[1]

    # persistence -----------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed learner needs: networks, targets, optimizers, counters (plain
        tensors and numbers, loadable with ``torch.load(weights_only=True)``)."""

        def copy_state(module: nn.Module) -> dict[str, torch.Tensor]:
            return {k: v.detach().clone() for k, v in module.state_dict().items()}

        return {
            "settings": self.settings.model_dump(mode="json"),
            "obs_dim": self.obs_dim,
            "low": self.low.tolist(),
            "high": self.high.tolist(),
            "actor": copy_state(self.actor),
            "critics": copy_state(self.critics),
            "actor_target": copy_state(self.actor_target),
            "critics_target": copy_state(self.critics_target),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "updates": self.updates,
            "actor_updates": self.actor_updates,
            "last_losses": dict(self.last_losses),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`; ``ValueError`` if it is another network's."""
        mine = self.settings.model_dump(mode="json")
        theirs = state.get("settings", {})
        for key in ("algorithm", "actor_hidden", "critic_hidden", "critic_last_activation"):
            # a checkpoint from before a field existed has that field's default
            their = theirs.get(key, DDPGSettings.model_fields[key].default)
            if list(np.atleast_1d(mine[key])) != list(np.atleast_1d(their)):
                raise ValueError(f"checkpoint {key} {their!r}, learner {mine[key]!r}")
        if state.get("obs_dim") != self.obs_dim or state.get("low") != self.low.tolist():
            raise ValueError("checkpoint of another observation or action space")
        self.actor.load_state_dict(state["actor"])
        self.critics.load_state_dict(state["critics"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critics_target.load_state_dict(state["critics_target"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.counts = (int(state["updates"]), int(state["actor_updates"]))
        self.last_losses = {k: float(v) for k, v in state.get("last_losses", {}).items()}


# an in-process replay buffer (the baseline the replay learner is benchmarked against) ------------
class ReplayBuffer:
    """A fixed-size ring of transitions sampled uniformly (for in-process training and the
    benchmark baseline; the service samples the replay server instead)."""

    def __init__(self, obs_dim: int, action_dim: int, capacity: int, seed: int = 0) -> None:
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, action_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, bool)  # the transition schema's dtypes
        self.size = 0
        self._next = 0
        self.rng = np.random.default_rng(seed)

    def add(
        self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, term: bool
    ) -> None:
        i = self._next
        self.obs[i], self.action[i], self.reward[i] = np.ravel(obs), np.ravel(action), reward
        self.next_obs[i], self.terminated[i] = np.ravel(next_obs), bool(term)
        self._next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_arrays(self, count: int) -> dict[str, np.ndarray]:
        idx = self.rng.integers(0, self.size, size=count)
        return {
            "obs": self.obs[idx],
            "action": self.action[idx],
            "reward": self.reward[idx],
            "next_obs": self.next_obs[idx],
            "terminated": self.terminated[idx],
        }

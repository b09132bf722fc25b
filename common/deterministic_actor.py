"""The deterministic policy ``mu(s)`` of DDPG/TD3, and the one place that builds any published
network from its :class:`~seasnake.common.model.ModelSpec`.

The replay learner (``services/learner/ddpg.py``) trains this actor and publishes its flat
parameters with a spec whose ``policy`` is ``"deterministic"``; exploring actors rebuild it
from that spec with :func:`build_policy` (which builds an ``ActorCritic`` for every other spec),
so the wire, the learner client and the checkpoints stay the same for both kinds of network.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from seasnake.common.model import ActorCritic, FlatParams, ModelSpec, mlp

__all__ = ["DeterministicActor", "build_policy", "deterministic_spec", "mlp"]


def deterministic_spec(
    observation_space: spaces.Space, action_space: spaces.Space, hidden: tuple[int, ...]
) -> ModelSpec:
    """The spec of a deterministic actor for a ``Box`` observation and a bounded ``Box`` action."""
    if not isinstance(observation_space, spaces.Box):
        raise ValueError(f"the replay learner needs a Box observation, got {observation_space}")
    if not isinstance(action_space, spaces.Box):
        raise ValueError(f"the replay learner needs Box actions, got {action_space}")
    low = np.asarray(action_space.low, dtype=float).ravel()
    high = np.asarray(action_space.high, dtype=float).ravel()
    if not (np.isfinite(low).all() and np.isfinite(high).all() and (high > low).all()):
        raise ValueError("the replay learner needs finite action bounds with low < high")
    return ModelSpec(
        obs_dim=math.prod(observation_space.shape),
        action_kind="continuous",
        action_dim=low.size,
        action_low=low.tolist(),
        action_high=high.tolist(),
        actor_hidden=hidden,
        policy="deterministic",
    )


class DeterministicActor(FlatParams, nn.Module):
    """``mu(s)``: a ReLU MLP of ``spec.actor_hidden`` (any depth: the spec carries the shape, so
    actors and ``eval-track`` rebuild it from the weights' spec) whose tanh output is scaled to
    the action box ``[low, high]``."""

    scale: torch.Tensor  # buffers (register_buffer)
    bias: torch.Tensor

    def __init__(self, spec: ModelSpec) -> None:
        super().__init__()
        if spec.policy != "deterministic" or spec.action_kind != "continuous":
            raise ValueError("a DeterministicActor needs a deterministic, continuous spec")
        self.spec = spec
        low = torch.tensor(spec.action_low, dtype=torch.float32)
        high = torch.tensor(spec.action_high, dtype=torch.float32)
        self.net = mlp([spec.obs_dim, *spec.actor_hidden, spec.action_dim])
        self.register_buffer("scale", (high - low) / 2)
        self.register_buffer("bias", (high + low) / 2)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs)) * self.scale + self.bias

    @torch.no_grad()
    def act(self, obs: np.ndarray, greedy: bool = True) -> np.ndarray:
        """The action for one observation, float32 ``(action_dim,)`` (always greedy: the
        exploring actors add their noise outside)."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(1, -1))
        return self(x)[0].numpy()


def build_policy(spec: ModelSpec) -> ActorCritic | DeterministicActor:
    """The network a spec describes (what actors run and checkpoints hold)."""
    if spec.policy == "deterministic":
        return DeterministicActor(spec)
    return ActorCritic(spec)

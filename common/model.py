"""The paper's actor-critic, built from gymnasium spaces, with flat views for the wire.

Inputs are standardised first, ``(obs - obs_shift) / obs_scale`` with fixed statistics that are
part of the spec (so they travel with the weights, into checkpoints and to every actor; the
window policy's come from the trial database, ``window_mdp.WINDOW_STATE_SHIFT``). Actor: hidden
ReLU layers (two by default; ``actor_hidden`` sets any depth), then a softmax over discrete
actions (or a Gaussian for continuous actions). Critic: one hidden ReLU layer and a linear value
output (``value_activation="relu"`` is the paper's choice: a ReLU there is dead, V = 0 and no
gradient, wherever its input is negative, which is how the main job's critic died).

Per-row spaces: the windows' observation ``Box(shape=(6, 7))`` with ``MultiDiscrete([9] * 6)`` is
one 7-input, 9-way policy shared by the 6 rows, which is how the paper's 6 workers share one
global network. :meth:`ModelSpec.from_spaces` detects that form.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
import torch
from gymnasium import spaces
from pydantic import BaseModel, Field, model_validator
from torch import nn
from torch.distributions import Categorical, Distribution, Normal

#: Most hidden layers a spec may ask for (a spec arrives with the weights: a peer must not make
#: an actor build a network of a million layers).
MAX_DEPTH = 16


class ModelSpec(BaseModel):
    """Everything needed to rebuild the network (sent with the weights)."""

    obs_dim: int = Field(gt=0)
    action_kind: Literal["discrete", "continuous"]
    n_actions: int = Field(default=0, ge=0, description="discrete: number of actions")
    action_dim: int = Field(default=0, ge=0, description="continuous: action vector size")
    rows: int = Field(default=0, ge=0, description=">0: per-row policy shared across rows")
    actor_hidden: tuple[int, ...] = Field(
        default=(64, 64),
        min_length=1,
        max_length=MAX_DEPTH,
        description="actor hidden widths, any depth up to MAX_DEPTH",
    )
    critic_hidden: int = 64
    value_activation: Literal["relu", "none"] = "none"
    obs_shift: list[float] = Field(
        default_factory=list, description="input standardisation: subtracted (empty: none)"
    )
    obs_scale: list[float] = Field(
        default_factory=list, description="input standardisation: divided by (empty: none)"
    )

    @model_validator(mode="after")
    def _check_standardisation(self) -> ModelSpec:
        for name in ("obs_shift", "obs_scale"):
            values = getattr(self, name)
            if values and len(values) != self.obs_dim:
                raise ValueError(f"{name} needs {self.obs_dim} values, got {len(values)}")
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"{name} must be finite")
        if any(not v > 0 for v in self.obs_scale):
            raise ValueError("obs_scale must be positive")
        return self

    action_low: list[float] = Field(default_factory=list)
    action_high: list[float] = Field(default_factory=list)
    policy: Literal["actor_critic", "deterministic"] = Field(
        default="actor_critic",
        description="actor_critic: ActorCritic below; deterministic: the replay learner's "
        "DDPG/TD3 actor (common/deterministic_actor.py), continuous actions only",
    )

    @classmethod
    def from_spaces(
        cls, observation_space: spaces.Space, action_space: spaces.Space, **widths: Any
    ) -> ModelSpec:
        """Infer the network's input and output from an environment's spaces."""
        if not isinstance(observation_space, spaces.Box):
            raise ValueError(f"observation space must be a Box, got {observation_space}")
        shape = observation_space.shape
        if isinstance(action_space, spaces.Discrete):
            return cls(
                obs_dim=math.prod(shape),
                action_kind="discrete",
                n_actions=int(action_space.n),
                **widths,
            )
        if isinstance(action_space, spaces.MultiDiscrete):
            nvec = np.asarray(action_space.nvec)
            if nvec.ndim != 1 or len(shape) != 2 or shape[0] != len(nvec) or len(set(nvec)) != 1:
                raise ValueError(
                    "MultiDiscrete actions need a (rows, features) observation with one "
                    f"same-sized choice per row; got {shape} and {nvec.tolist()}"
                )
            return cls(
                obs_dim=shape[1],
                action_kind="discrete",
                n_actions=int(nvec[0]),
                rows=int(shape[0]),
                **widths,
            )
        if isinstance(action_space, spaces.Box):
            return cls(
                obs_dim=math.prod(shape),
                action_kind="continuous",
                action_dim=math.prod(action_space.shape),
                action_low=np.asarray(action_space.low, dtype=float).ravel().tolist(),
                action_high=np.asarray(action_space.high, dtype=float).ravel().tolist(),
                **widths,
            )
        raise ValueError(f"unsupported action space {action_space}")


Activation = Literal["relu", "tanh"]
_ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh}


def mlp(
    sizes: Sequence[int], activation: Activation = "relu", last_hidden: Activation | None = None
) -> nn.Sequential:
    """Linear layers with ``activation`` between them (none after the output layer);
    ``last_hidden`` replaces it after the last hidden layer (the trajectory-tracking seed's
    critic: ReLU, ReLU, then tanh)."""
    layers: list[nn.Module] = []
    n_hidden = len(sizes) - 2
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < n_hidden:
            kind = last_hidden if (i == n_hidden - 1 and last_hidden is not None) else activation
            layers.append(_ACTIVATIONS[kind]())
    return nn.Sequential(*layers)


class FlatParams(nn.Module):
    """The flat float32 view of a network's parameters that the wire and checkpoints carry
    (parameters only: buffers follow from the spec). Mixed into every published network."""

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def flat_params(self) -> np.ndarray:
        vector = nn.utils.parameters_to_vector(self.parameters())
        return vector.detach().numpy().astype(np.float32)

    def load_flat_params(self, flat: np.ndarray) -> None:
        vector = torch.as_tensor(np.asarray(flat, dtype=np.float32))
        if vector.numel() != self.num_params():
            raise ValueError(f"expected {self.num_params()} parameters, got {vector.numel()}")
        with torch.no_grad():
            nn.utils.vector_to_parameters(vector, self.parameters())


class ActorCritic(FlatParams, nn.Module):
    """Policy and value networks of one agent (one window, or one environment row)."""

    obs_shift: torch.Tensor  # buffers (register_buffer)
    obs_scale: torch.Tensor

    def __init__(self, spec: ModelSpec) -> None:
        super().__init__()
        self.spec = spec
        # Derived from the spec, so not saved in state dicts (old checkpoints load unchanged).
        shift = spec.obs_shift or [0.0] * spec.obs_dim
        scale = spec.obs_scale or [1.0] * spec.obs_dim
        self.register_buffer("obs_shift", torch.tensor(shift), persistent=False)
        self.register_buffer("obs_scale", torch.tensor(scale), persistent=False)
        out = spec.n_actions if spec.action_kind == "discrete" else spec.action_dim
        self.actor = mlp([spec.obs_dim, *spec.actor_hidden, out])
        critic: list[nn.Module] = [
            nn.Linear(spec.obs_dim, spec.critic_hidden),
            nn.ReLU(),
            nn.Linear(spec.critic_hidden, 1),
        ]
        if spec.value_activation == "relu":
            critic.append(nn.ReLU())
        self.critic = nn.Sequential(*critic)
        if spec.action_kind == "continuous":
            self.log_std = nn.Parameter(torch.full((spec.action_dim,), -0.5))

    def forward(self, obs: torch.Tensor) -> tuple[Distribution, torch.Tensor]:
        """Action distribution and state value for a batch of observations ``(..., obs_dim)``."""
        x = self.standardise(obs)
        logits = self.actor(x)
        value = self.critic(x).squeeze(-1)
        if self.spec.action_kind == "discrete":
            return Categorical(logits=logits), value
        return Normal(logits, self.log_std.exp().expand_as(logits)), value

    def standardise(self, obs: torch.Tensor) -> torch.Tensor:
        """The network's input: ``(obs - obs_shift) / obs_scale`` (identity when unset)."""
        return (obs - self.obs_shift) / self.obs_scale

    @torch.no_grad()
    def act(self, obs: np.ndarray, greedy: bool = False) -> np.ndarray:
        """Actions for one environment observation (per-row for row policies)."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if not self.spec.rows:
            x = x.reshape(-1, self.spec.obs_dim)
        dist, _ = self(x)
        if self.spec.action_kind == "discrete":
            action = dist.probs.argmax(-1) if greedy else dist.sample()
            result = action.numpy().astype(np.int64)
            return result if self.spec.rows else result.reshape(())
        action = dist.mean if greedy else dist.sample()
        result = action.numpy().astype(np.float32).reshape(-1)
        if self.spec.action_low:
            result = np.clip(result, self.spec.action_low, self.spec.action_high)
        return result

    # flat views for the wire ---------------------------------------------------------------

    def flat_grads(self) -> np.ndarray:
        """Concatenated gradients (zeros where a parameter has none), float32."""
        parts = [
            (p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1)
            for p in self.parameters()
        ]
        return torch.cat(parts).detach().numpy().astype(np.float32)

    def load_flat_grads(self, flat: np.ndarray) -> None:
        vector = torch.as_tensor(np.asarray(flat, dtype=np.float32))
        if vector.numel() != self.num_params():
            raise ValueError(f"expected {self.num_params()} gradients, got {vector.numel()}")
        offset = 0
        for p in self.parameters():
            n = p.numel()
            p.grad = vector[offset : offset + n].view_as(p).clone()
            offset += n


def window_policy_spec(n_windows: int = 6, **widths: Any) -> ModelSpec:
    """The paper's network: a window's 7-number state in, its 9 shape increments out.

    This is the spec of ``seasnake/SnakeWindows-v0`` (one policy shared by the window rows),
    available without building the simulator, with the window states' fixed standardisation.
    """
    from seasnake.common.window_mdp import (
        N_ACTIONS,
        STATE_SIZE,
        WINDOW_STATE_SCALE,
        WINDOW_STATE_SHIFT,
    )

    fields: dict[str, object] = {
        "obs_shift": list(WINDOW_STATE_SHIFT),
        "obs_scale": list(WINDOW_STATE_SCALE),
        **widths,
    }
    return ModelSpec(
        obs_dim=STATE_SIZE, action_kind="discrete", n_actions=N_ACTIONS, rows=n_windows, **fields
    )

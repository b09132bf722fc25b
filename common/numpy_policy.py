"""The policy's forward pass in numpy, for actors that choose one action per message.

A ``window`` worker answers every control step with the action of one 7-number state. Through
torch that is ``ActorCritic.act``: the actor *and* the critic, a ``Categorical`` built and
validated, torch's dispatch on every layer, about 190 us of CPU on this machine for 7x64x64x9
multiply-adds. The same logits in numpy, softmax and one uniform draw cost about 17 us. The
window session runs 6 of these per control step on 2 cores, in lockstep with the body, so the
difference is on the session's critical path (``docs/benchmarks.md``, window session profile).

:class:`NumpyActor` is a snapshot of a discrete :class:`~seasnake.common.model.ActorCritic`'s
actor network: build a new one when the weights change. It samples from exactly the policy's
distribution (``softmax(logits)``), from its own numpy generator, so its random stream differs
from torch's; greedy actions are the argmax, as ``ActorCritic.act(greedy=True)``.
"""

from __future__ import annotations

import numpy as np
import torch

from seasnake.common.model import ActorCritic


class NumpyActor:
    """The actor network of a discrete-action :class:`ActorCritic`, copied into numpy."""

    def __init__(self, model: ActorCritic, rng: np.random.Generator | None = None) -> None:
        if model.spec.action_kind != "discrete":
            raise ValueError("NumpyActor samples discrete actions only")
        layers = [m for m in model.actor if isinstance(m, torch.nn.Linear)]
        between = list(model.actor)[1::2]
        if len(layers) != len(model.actor) // 2 + 1 or not all(
            isinstance(m, torch.nn.ReLU) for m in between
        ):
            raise ValueError("expected Linear layers separated by one ReLU each")
        # (in, out) float64 weights: x @ W + b, ReLU between layers as in ActorCritic.actor
        self.layers = [
            (
                layer.weight.detach().numpy().astype(np.float64).T.copy(),
                layer.bias.detach().numpy().astype(np.float64).copy(),
            )
            for layer in layers
        ]
        self.obs_dim = model.spec.obs_dim
        # the model's input standardisation, as ActorCritic.standardise applies it
        self.shift = model.obs_shift.detach().numpy().astype(np.float64)
        self.scale = model.obs_scale.detach().numpy().astype(np.float64)
        self.rng = rng if rng is not None else np.random.default_rng()

    def logits(self, obs: np.ndarray) -> np.ndarray:
        """``(rows, n_actions)`` logits of ``(rows, obs_dim)`` observations (or one row)."""
        x = (np.asarray(obs, dtype=np.float64).reshape(-1, self.obs_dim) - self.shift) / self.scale
        last = len(self.layers) - 1
        for k, (weight, bias) in enumerate(self.layers):
            x = x @ weight + bias
            if k < last:
                np.maximum(x, 0.0, out=x)
        return x

    def probs(self, obs: np.ndarray) -> np.ndarray:
        """The policy's action probabilities, ``softmax(logits)`` per row."""
        logits = self.logits(obs)
        e = np.exp(logits - logits.max(axis=1, keepdims=True))
        return e / e.sum(axis=1, keepdims=True)

    def act(self, obs: np.ndarray, greedy: bool = False) -> np.ndarray:
        """One action per row (int64), sampled from the policy or its argmax."""
        if greedy:
            return self.logits(obs).argmax(axis=1).astype(np.int64)
        cumulative = np.cumsum(self.probs(obs), axis=1)
        draws = self.rng.random((len(cumulative), 1)) * cumulative[:, -1:]
        chosen = (cumulative <= draws).sum(axis=1)
        return np.minimum(chosen, cumulative.shape[1] - 1).astype(np.int64)

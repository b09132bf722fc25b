"""Validating and applying one A3C gradient packet to the global weights with Adam.

The learner never runs the network forward: it only turns gradients into new weights. So the
weights live here as one flat float32 vector (in ``ActorCritic.parameters()`` order, exactly the
wire's layout) with one Adam over it. Adam and norm clipping are elementwise / global-norm
operations, so this is the same update as Adam over the module's separate tensors, minus the
per-tensor overhead.

A packet is checked completely before anything is touched: shape, dtype, finiteness, a sane
norm, the version it was computed on (not from the future; not stale under the policy of
:mod:`~seasnake.services.learner.freshness`, which counts staleness in the sender's own updates)
and its ``(actor_id, seq)`` (not seen before). A rejected packet raises :class:`Rejected` with a
counter label and leaves weights and optimizer state bit-identical.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from seasnake.common.codec import FRAME_REASONS, FrameError, require
from seasnake.common.messages.learner import GradientPacket
from seasnake.common.model import ActorCritic, ModelSpec
from seasnake.services.learner.freshness import OwnUpdateLag
from seasnake.services.learner.kind import Applied, ModelMismatchError, Rejected
from seasnake.services.learner.sequences import SeenSequences

__all__ = ["REJECTION_REASONS", "Applied", "GradientApplier", "ModelMismatchError", "Rejected"]

REJECTION_REASONS = (
    *FRAME_REASONS,
    "grad_too_large",
    "future_version",
    "stale",
    "duplicate",
    "queue_full",
    "implausible_counters",
    "outlier_norm",
)


class GradientApplier:
    """The global weights, their Adam state and version, and the packet checks."""

    def __init__(
        self,
        spec: ModelSpec,
        *,
        lr: float = 1e-4,
        eps: float = 1e-8,
        max_grad_norm: float = 0.0,
        max_staleness: int = 32,
        max_own_lag: int = 8,
        reject_grad_norm: float = 1e6,
        seed: int = 0,
    ) -> None:
        self.spec = spec
        torch.manual_seed(seed)
        self.model = ActorCritic(spec)
        self.num_params = self.model.num_params()
        self.theta = torch.nn.Parameter(torch.from_numpy(self.model.flat_params().copy()))
        self._grad = torch.zeros_like(self.theta.data)
        self._grad_np = self._grad.numpy()
        self.theta.grad = self._grad
        # One flat tensor and the fused CPU kernel: about 35 us a step for the paper's network.
        self.optimizer = torch.optim.Adam([self.theta], lr=lr, eps=eps, fused=True)
        self.max_grad_norm = max_grad_norm
        self.max_staleness = max_staleness
        self.own_lags = OwnUpdateLag(max_own_lag)
        self.reject_grad_norm = reject_grad_norm
        self.version = 0
        self.seen = SeenSequences()

    # checks --------------------------------------------------------------------------------
    @property
    def max_own_lag(self) -> int:
        return self.own_lags.max_own_lag

    def check(
        self, packet: GradientPacket, arrays: Mapping[str, np.ndarray]
    ) -> tuple[np.ndarray, float, int]:
        """The packet's gradient, its norm and its own lag if it may be applied now; else
        raise :class:`Rejected`."""
        try:
            grad = require(arrays, "grad", dtype="<f4", shape=(self.num_params,), finite=True)
        except FrameError as exc:
            raise Rejected(exc.reason, exc.detail) from None
        if len(arrays) != 1:
            extra = sorted(set(arrays) - {"grad"})
            raise Rejected("bad_array", f"unexpected arrays {extra}")
        with np.errstate(over="ignore"):  # an overflow gives inf, which is rejected below
            norm = float(np.sqrt(np.dot(grad, grad)))
        if not norm <= self.reject_grad_norm:
            raise Rejected("grad_too_large", f"norm {norm:.3g} > {self.reject_grad_norm:.3g}")
        if packet.weights_version > self.version:
            raise Rejected(
                "future_version",
                f"computed on version {packet.weights_version}, learner is at {self.version}",
            )
        lag = self.version - packet.weights_version
        own_lag = self.own_lags.own_lag(packet.actor_id, packet.weights_version)
        if lag > self.max_staleness and own_lag > self.max_own_lag:
            raise Rejected(
                "stale",
                f"lag {lag} > {self.max_staleness} versions and {own_lag} > {self.max_own_lag} "
                "of the actor's own gradients applied since its weights",
            )
        if self.seen.seen(packet.actor_id, packet.seq):
            raise Rejected("duplicate", f"({packet.actor_id!r}, {packet.seq}) already applied")
        return grad, norm, own_lag

    # update --------------------------------------------------------------------------------
    def apply(self, packet: GradientPacket, arrays: Mapping[str, np.ndarray]) -> Applied:
        """Check the packet, then take one Adam step with its gradient."""
        grad, norm, own_lag = self.check(packet, arrays)
        lag = self.version - packet.weights_version
        np.copyto(self._grad_np, grad)
        clipped = bool(self.max_grad_norm and norm > self.max_grad_norm)
        if clipped:
            self._grad.mul_(self.max_grad_norm / (norm + 1e-6))
        self.optimizer.step()
        self.version += 1
        self.seen.add(packet.actor_id, packet.seq)
        self.own_lags.applied(packet.actor_id, self.version)
        return Applied(
            version=self.version, lag=lag, own_lag=own_lag, grad_norm=norm, clipped=clipped
        )

    def params(self) -> np.ndarray:
        """A copy of the current flat weights (float32)."""
        return self.theta.detach().numpy().copy()

    # persistence ---------------------------------------------------------------------------
    def synced_model(self) -> ActorCritic:
        """The module with the current weights loaded (for checkpoints and evaluation)."""
        self.model.load_flat_params(self.theta.detach().numpy())
        return self.model

    def restore(self, payload: Mapping[str, Any]) -> None:
        """Continue from a loaded checkpoint (weights, Adam state, version, seen sequences)."""
        spec = ModelSpec.model_validate(payload["model_spec"])
        if spec != self.spec:
            raise ModelMismatchError(
                f"the checkpoint's model {spec.model_dump()} differs from the configured "
                f"{self.spec.model_dump()}; use a fresh --checkpoint-dir or the same model flags"
            )
        self.model.load_state_dict(payload["model_state"])
        with torch.no_grad():
            self.theta.copy_(torch.from_numpy(self.model.flat_params()))
        optimizer_state = payload.get("optimizer_state") or {}
        if optimizer_state:
            hyper = {k: self.optimizer.param_groups[0][k] for k in ("lr", "eps")}
            self.optimizer.load_state_dict(optimizer_state)
            for group in self.optimizer.param_groups:
                group.update(hyper)  # today's flags win over the checkpoint's
        self.theta.grad = self._grad
        self.version = int(payload["version"])
        self.seen.load_state_dict(payload.get("counters", {}).get("seen_sequences", {}))
        self.own_lags.clear()

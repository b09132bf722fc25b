"""What a gradient packet may claim, checked before it is applied (issue 25).

A valid actor identity can send any header it likes; these checks bound what one packet can do
to the learner's counters and, optionally, to its weights:

- **counters**: ``env_steps`` at most ``max_env_steps_per_gradient`` (what one gradient's batch
  can hold), ``episodes`` at most its ``env_steps`` (every finished episode ended on a step of
  this batch), at most ``episodes`` returns, every return within ``max_metric_abs``; otherwise
  the packet is rejected as ``implausible_counters`` and counts nowhere;
- **robust** (``LearnerSettings.robust``): a gradient whose norm exceeds ``robust_norm_factor``
  times the median norm of the last :data:`WINDOW` applied gradients is rejected as
  ``outlier_norm`` (screening starts after :data:`WARMUP` applied gradients). The learner clips
  to ``max_grad_norm`` anyway; this stops an actor that sends gradients just under the clip,
  several times the honest ones' size.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from seasnake.common.messages.learner import GradientPacket
from seasnake.services.learner.kind import Rejected

if TYPE_CHECKING:
    from seasnake.services.learner.settings import LearnerSettings

WINDOW = 256
WARMUP = 32


class PacketScreen:
    """The counter bounds and the optional norm screen of one learner."""

    def __init__(self, settings: LearnerSettings) -> None:
        self.max_env_steps = settings.max_env_steps_per_gradient
        self.max_metric_abs = settings.max_metric_abs
        self.robust = settings.robust
        self.factor = settings.robust_norm_factor
        self.norms: deque[float] = deque(maxlen=WINDOW)
        self._median: float | None = None
        self.screened = 0

    def check(self, packet: GradientPacket, arrays: Mapping[str, np.ndarray]) -> None:
        """Raise :class:`Rejected` unless ``packet`` may be applied."""
        if packet.env_steps > self.max_env_steps:
            raise Rejected(
                "implausible_counters",
                f"env_steps {packet.env_steps} > {self.max_env_steps} in one gradient",
            )
        if packet.episodes > max(packet.env_steps, 0) or len(packet.episode_returns) > max(
            packet.episodes, 0
        ):
            raise Rejected(
                "implausible_counters",
                f"{packet.episodes} episodes, {len(packet.episode_returns)} returns in "
                f"{packet.env_steps} env steps",
            )
        for value in packet.episode_returns:
            if not math.isfinite(value) or abs(value) > self.max_metric_abs:
                raise Rejected(
                    "implausible_counters",
                    f"episode return {value:.3g} beyond {self.max_metric_abs:.3g}",
                )
        if self.robust and self._median is not None:
            grad = arrays.get("grad")
            if isinstance(grad, np.ndarray) and grad.dtype == np.float32:
                with np.errstate(over="ignore"):
                    norm = float(np.sqrt(np.dot(grad, grad)))
                if not norm <= self.factor * self._median:
                    self.screened += 1
                    raise Rejected(
                        "outlier_norm",
                        f"norm {norm:.3g} > {self.factor:g} x median {self._median:.3g}",
                    )

    def applied(self, norm: float) -> None:
        """Account an applied gradient's norm in the running estimate."""
        if not self.robust or not math.isfinite(norm):
            return
        self.norms.append(norm)
        if len(self.norms) >= WARMUP and (len(self.norms) % 8 == 0 or self._median is None):
            self._median = float(np.median(np.fromiter(self.norms, np.float64)))

    def metric(self, value: float) -> bool:
        """Whether a reported metric (a loss) is within bounds."""
        return math.isfinite(value) and abs(value) <= self.max_metric_abs

    def status(self) -> dict[str, Any]:
        return {
            "robust": self.robust,
            "median_norm": self._median,
            "outliers": self.screened,
            "max_env_steps_per_gradient": self.max_env_steps,
            "max_metric_abs": self.max_metric_abs,
        }

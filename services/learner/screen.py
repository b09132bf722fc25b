"""What a gradient packet may claim, checked before it is applied (issue 25).

A valid actor identity can send any header it likes; these checks bound what one packet can do
to the learner's counters and, optionally, to its weights:

- **counters**: ``env_steps`` at most ``max_env_steps_per_gradient`` (what one gradient's batch
  can hold), ``episodes`` at most its ``env_steps`` (every finished episode ended on a step of
  this batch), at most ``episodes`` returns, every return within ``max_metric_abs``; otherwise
  the packet is rejected as ``implausible_counters`` and counts nowhere;
- **robust** (``LearnerSettings.robust``): a gradient whose norm exceeds ``robust_norm_factor``
  times the *running estimate* is rejected as ``outlier_norm``. The estimate is a vote, one per
  identity: each identity's median norm over its last :data:`WINDOW` gradients (accepted or
  not, so the estimate follows honest gradients that grow as training goes on), and the median
  of those medians over the identities with at least :data:`MIN_NORMS` of them (screening
  starts once one identity has). An identity moves only its own vote, so with the
  honest ones in the majority it cannot move the estimate, whatever it sends. The learner
  clips to ``max_grad_norm`` anyway; this stops an actor that sends gradients just under the
  clip, several times the honest ones' size;
- **robust directions**: an identity whose persistent direction does not agree with at least
  half of the others to a cosine of ``robust_min_cosine`` is rejected as ``outlier_direction``
  (``direction_vote.py``; -1 only reports the agreement).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from seasnake.common.messages.learner import GradientPacket
from seasnake.services.learner.direction_vote import DirectionVote
from seasnake.services.learner.kind import Rejected

if TYPE_CHECKING:
    from seasnake.services.learner.settings import LearnerSettings

WINDOW = 64  # norms kept per identity
MIN_NORMS = 8  # an identity votes once it sent this many
REESTIMATE_EVERY = 16  # checks between two estimates
MAX_IDENTITIES = 1024


class PacketScreen:
    """The counter bounds and the optional norm screen of one learner."""

    def __init__(self, settings: LearnerSettings, num_params: int) -> None:
        self.max_env_steps = settings.max_env_steps_per_gradient
        self.max_metric_abs = settings.max_metric_abs
        self.robust = settings.robust
        self.factor = settings.robust_norm_factor
        self.norms: dict[str, deque[float]] = {}
        self._estimate: float | None = None
        self._checks = 0
        self.screened = 0
        self.directions = (
            DirectionVote(num_params, settings.robust_min_cosine) if settings.robust else None
        )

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
        if self.robust:
            self._screen(packet.actor_id, arrays.get("grad"))

    def _screen(self, actor_id: str, grad: object) -> None:
        """Both votes see every gradient (so each follows what its identity sends); the norm's
        verdict is given after the direction's, and an identity whose direction is out of
        agreement has no say in the norm estimate (a noise guest's constant norm of 39 beside
        honest norms of about 260 had honest gradients rejected as ``outlier_norm`` twice as
        often)."""
        if not isinstance(grad, np.ndarray) or grad.dtype != np.float32 or grad.ndim != 1:
            return  # the kind's own checks reject it
        with np.errstate(over="ignore"):
            norm = float(np.sqrt(np.dot(grad, grad)))
        if not math.isfinite(norm):
            return
        own = self.norms.get(actor_id)
        if own is None:
            if len(self.norms) >= MAX_IDENTITIES:
                self.norms.pop(next(iter(self.norms)))
            own = self.norms[actor_id] = deque(maxlen=WINDOW)
        own.append(norm)
        self._checks += 1
        if self._estimate is None or self._checks % REESTIMATE_EVERY == 0:
            self._estimate = self.estimate()
        if self.directions is not None:
            self.directions.check(actor_id, grad, norm)
        if self._estimate is not None and norm > self.factor * self._estimate:
            self.screened += 1
            raise Rejected(
                "outlier_norm",
                f"norm {norm:.3g} > {self.factor:g} x the identities' median {self._estimate:.3g}",
            )

    def estimate(self) -> float | None:
        """The median over identities of each one's median norm (``None``: no votes yet, or
        all of them zero)."""
        outliers = set() if self.directions is None else self.directions.outliers
        votes = [
            float(np.median(np.fromiter(norms, np.float64)))
            for actor_id, norms in self.norms.items()
            if len(norms) >= MIN_NORMS and actor_id not in outliers
        ]
        middle = float(np.median(votes)) if votes else 0.0
        return middle if middle > 0 else None

    def metric(self, value: float) -> bool:
        """Whether a reported metric (a loss) is within bounds."""
        return math.isfinite(value) and abs(value) <= self.max_metric_abs

    def status(self) -> dict[str, Any]:
        return {
            "robust": self.robust,
            "median_norm": self._estimate,
            "voters": sum(len(n) >= MIN_NORMS for n in self.norms.values()),
            "outliers": self.screened,
            "directions": None if self.directions is None else self.directions.status(),
            "max_env_steps_per_gradient": self.max_env_steps,
            "max_metric_abs": self.max_metric_abs,
        }

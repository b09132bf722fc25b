"""The default learner kind (``a3c``): the paper's global network, updated by actors' gradients.

Actors compute A3C gradients on their copies and push them; this kind checks each packet and
takes one Adam step with it (:class:`~seasnake.services.learner.apply.GradientApplier`), so it
never runs the network forward itself.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from seasnake.common.messages.learner import GradientPacket
from seasnake.services.learner.apply import GradientApplier
from seasnake.services.learner.kind import Applied, LearnerKind, LearnerState

if TYPE_CHECKING:
    from seasnake.services.learner.settings import LearnerSettings


class A3CGradientLearner(GradientApplier, LearnerKind):
    """Adam over the flat weights of one ``ActorCritic``, one step per accepted gradient."""

    name = "a3c"
    takes_gradients = True

    def __init__(self, settings: LearnerSettings) -> None:
        GradientApplier.__init__(
            self,
            settings.model_spec(),
            lr=settings.lr,
            eps=settings.adam_eps,
            max_grad_norm=settings.max_grad_norm,
            max_staleness=settings.max_staleness,
            max_own_lag=settings.max_own_lag,
            seed=settings.seed,
        )

    def weights(self) -> np.ndarray:
        return self.theta.detach().numpy()

    def apply_gradient(self, packet: GradientPacket, arrays: Mapping[str, np.ndarray]) -> Applied:
        return self.apply(packet, arrays)

    def state(self) -> LearnerState:
        return LearnerState(
            model=self.synced_model(),
            optimizer_state=self.optimizer.state_dict(),
            counters={"seen_sequences": self.seen.state_dict()},
        )

    def restore(self, payload: Mapping[str, Any]) -> None:
        GradientApplier.restore(self, payload)

    def status(self) -> dict[str, Any]:
        return {"max_staleness": self.max_staleness, "max_own_lag": self.max_own_lag}

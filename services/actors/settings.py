"""Every setting of an A3C actor in one model, with the paper's values as defaults.

Sartoretti et al. (ICRA 2018): gamma 0.995, entropy weight 0.01, a global update at the end of
each 89-step episode. The learning rate (Adam, 1e-4 in the paper) belongs to the learner
(``seasnake learner --lr``), because the actors only compute gradients.
"""

from __future__ import annotations

from pydantic import BaseModel, Field


class A3CSettings(BaseModel):
    """The A3C worker's hyperparameters (paper Eq. 9-10)."""

    gamma: float = Field(default=0.995, gt=0, le=1, description="discount factor")
    n_steps: int = Field(
        default=89, ge=1, le=100_000, description="rollout length (or an episode's end)"
    )
    entropy_coef: float = Field(default=0.01, ge=0, description="entropy bonus weight (beta)")
    value_coef: float = Field(default=0.5, ge=0, description="weight of the value loss")
    max_grad_norm: float | None = Field(
        default=None, gt=0, description="clip the gradient's norm before pushing it (None: off)"
    )


class BusClientSettings(BaseModel):
    """Bounds of the bus clients' buffers and backoff while a peer is away."""

    max_pending_gradients: int = Field(default=4, ge=1, description="kept while no learner")
    transition_batch: int = Field(default=256, ge=1, description="transitions per replay frame")
    max_pending_batches: int = Field(default=64, ge=1, description="kept while no replay")
    backoff_initial_s: float = Field(default=0.1, gt=0)
    backoff_max_s: float = Field(default=5.0, gt=0)
    sync_timeout_s: float = Field(
        default=0.5, gt=0, description="longest wait for newer weights when a worker is ahead"
    )
    weights_timeout_s: float = Field(
        default=2.0, gt=0, description="a get for the learner's weights gives up after this"
    )

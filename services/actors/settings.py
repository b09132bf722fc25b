"""Every setting of an A3C actor in one model, with the paper's values as defaults.

Sartoretti et al. (ICRA 2018): gamma 0.995, entropy weight 0.01, a global update at the end of
each 89-step episode. The learning rate (Adam, 1e-4 in the paper) belongs to the learner
(``seasnake learner --lr``), because the actors only compute gradients.

The paper applied its on-policy loss (Eq. 10) to the logged actions of compliant trials too. On
logged data that loss has no minimum (a logged action with a negative advantage is pushed towards
log pi = -inf) and our offline training diverged with it (``docs/results.md``), so actors that
learn from logged trials use ``offline_policy_loss``, a weighted imitation of the logged actions
whose weights are never negative; ``policy_loss`` stays the paper's for an actor's own rollouts.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

#: ``a3c``: the paper's ``log pi(a|s) A`` (Eq. 10), for on-policy rollouts.
#: ``awr``: advantage-weighted regression, ``min(exp(z / beta), max_weight) log pi``, z the
#: batch-standardized advantage ``(A - mean A) / std A``.
#: ``crr_binary``: critic-regularized regression's indicator, ``1[A > 0] log pi``.
#: ``truncated_is``: ``min(1, pi/mu) log pi A`` with mu = 1, the logged controller being
#: deterministic: the weight is ``pi(a|s)`` itself (V-trace/ACER's truncation never acts).
PolicyLoss = Literal["a3c", "awr", "crr_binary", "truncated_is"]


class A3CSettings(BaseModel):
    """The A3C worker's hyperparameters (paper Eq. 9-10, and the loss for logged data)."""

    gamma: float = Field(default=0.995, gt=0, le=1, description="discount factor")
    n_steps: int = Field(
        default=89, ge=1, le=100_000, description="rollout length (or an episode's end)"
    )
    entropy_coef: float = Field(default=0.01, ge=0, description="entropy bonus weight (beta)")
    value_coef: float = Field(default=0.5, ge=0, description="weight of the value loss")
    max_grad_norm: float | None = Field(
        default=None,
        gt=0,
        description="clip the gradient's norm before pushing it (None: off; the learner clips)",
    )
    policy_loss: PolicyLoss = Field(
        default="a3c", description="policy term on the actor's own rollouts (paper: a3c)"
    )
    offline_policy_loss: PolicyLoss = Field(
        default="awr", description="policy term on logged trial episodes (offline actors)"
    )
    awr_beta: float = Field(
        default=1.0, gt=0, description="awr temperature (of the standardized advantage)"
    )
    max_weight: float = Field(default=20.0, gt=0, description="clip of the awr weights")
    offline_lambda: float | None = Field(
        default=0.95,
        ge=0,
        le=1,
        description="logged episodes: lambda-return bootstrapped from V at the episode's last "
        "state (the step is then only a bootstrap); None: the paper's return to the episode's "
        "end, as if the 89-step cut were a termination",
    )

    def for_logged_data(self) -> A3CSettings:
        """These settings with the policy term meant for logged (off-policy) episodes."""
        return self.model_copy(update={"policy_loss": self.offline_policy_loss})


class BusClientSettings(BaseModel):
    """Bounds of the replay clients' buffers and backoff while a peer is away (the learner
    client's are ``services.learner.client.LearnerClientSettings``)."""

    transition_batch: int = Field(default=256, ge=1, description="transitions per replay frame")
    max_pending_batches: int = Field(default=64, ge=1, description="kept while no replay")
    backoff_initial_s: float = Field(default=0.1, gt=0)
    backoff_max_s: float = Field(default=5.0, gt=0)
    weights_timeout_s: float = Field(
        default=2.0, gt=0, description="a get to replay (episodes) gives up after this"
    )

"""The knobs of the online Q-learners, with the seed's values where it gives them."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

Policy = Literal["random", "tabular", "ifdd"]
POLICIES: tuple[Policy, ...] = ("random", "tabular", "ifdd")


class QLearningSettings(BaseModel):
    """gamma and epsilon are the seed's; the learning rate and the iFDD relevance threshold are
    not published there, so they were fixed before the evaluation (docs/qlearning.md says how)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    gamma: float = Field(default=0.5, ge=0, lt=1, description="discount (the seed's 0.5)")
    epsilon: float = Field(default=0.05, ge=0, le=1, description="exploration (the seed's 0.05)")
    learning_rate: float = Field(
        default=0.5,
        gt=0,
        le=1,
        description="step size; iFDD divides it by the number of active features (as RLPy)",
    )
    discovery_threshold: float = Field(
        default=1.0,
        gt=0,
        description="iFDD: a conjunction is added once its accumulated |TD error| (m) reaches this",
    )
    max_features: int = Field(
        default=200_000, ge=1, description="iFDD: stop discovering beyond this many features"
    )

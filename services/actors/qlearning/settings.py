"""The knobs of the online Q-learners, with the seed's values where it gives them."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from seasnake.common.settings import field_default
from seasnake.services.actors.settings import ActorSettings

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


class QLearningActorSettings(ActorSettings):
    """``seasnake actor qlearning``: which trials this process hosts and how it records them
    (the learners' own knobs, with their defaults, are :class:`QLearningSettings`')."""

    trial: list[str] = Field(
        description="POLICY:SEED[:ITERATIONS[:JOINTS]], POLICY = random | tabular | ifdd; "
        "repeatable"
    )
    out: Path = Field(description="folder for the trials' records")
    iterations: int = Field(default=25_000, ge=1, description="default iterations per trial")
    joints: int = Field(default=3, ge=2, le=3, description="default joints (2 or 3)")
    learning_rate: float = Field(
        default=field_default(QLearningSettings, "learning_rate"),
        gt=0,
        le=1,
        description="step size",
    )
    threshold: float = Field(
        default=field_default(QLearningSettings, "discovery_threshold"),
        gt=0,
        description="iFDD relevance threshold, m",
    )
    stream: bool = Field(default=True, description="stream transitions to replay")
    checkpoint_every: int = Field(default=25_000, ge=1, description="rounds between record writes")

    def qlearning(self) -> QLearningSettings:
        return QLearningSettings(
            learning_rate=self.learning_rate, discovery_threshold=self.threshold
        )

"""The knobs of an actor's learner client, in a module of their own so that an actor's settings
(and so ``seasnake --help``) load without torch. ``services/learner/client.py`` re-exports them."""

from __future__ import annotations

from pydantic import BaseModel, Field


class LearnerClientSettings(BaseModel):
    """Buffers, freshness policy and backoff of an actor's learner client."""

    max_pending_gradients: int = Field(
        default=4, ge=1, description="gradients kept while no learner listens (oldest dropped)"
    )
    max_ahead: int | None = Field(
        default=2,
        ge=1,
        description="gradients on one weights version before waiting for the learner's next "
        "(None: never wait)",
    )
    refresh_after_s: float | None = Field(
        default=0.25,
        gt=0,
        description="a rollout longer than this takes the newest weights before its gradient "
        "(None: never)",
    )
    refresh_versions: int = Field(
        default=8,
        ge=0,
        description="after a slow rollout, also ask the learner (a get) when its weights moved "
        "on by more than this many versions during the rollout",
    )
    sync_timeout_s: float = Field(
        default=0.5, gt=0, description="longest wait for newer weights when ahead"
    )
    weights_timeout_s: float = Field(
        default=2.0, gt=0, description="a get for the learner's weights gives up after this"
    )
    backoff_initial_s: float = Field(default=0.1, gt=0, description="first wait while away")
    backoff_max_s: float = Field(default=5.0, gt=0, description="longest wait while away")

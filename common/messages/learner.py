"""Messages between actors and the learner: gradients in, weights out."""

from __future__ import annotations

from pydantic import Field

from seasnake.common.codec import Message
from seasnake.common.model import ModelSpec


class GradientPacket(Message):
    """One A3C gradient from one actor. Arrays: ``grad`` (float32, shape ``(num_params,)``).

    ``weights_version`` is the version of the weights the gradient was computed on; the learner
    rejects packets lagging more than its staleness limit. ``(actor_id, seq)`` is unique: a
    repeated pair is a duplicate and is rejected.
    """

    frame_type = "gradient"
    frame_version = 1

    actor_id: str = Field(min_length=1, max_length=128)
    actor_kind: str = Field(default="env", max_length=32)
    seq: int = Field(ge=0)
    weights_version: int = Field(ge=0)
    env_steps: int = Field(default=0, ge=0, description="env steps behind this gradient")
    episodes: int = Field(default=0, ge=0, description="episodes finished since last packet")
    episode_returns: list[float] = Field(default_factory=list, max_length=10_000)
    policy_loss: float = 0.0
    value_loss: float = 0.0
    entropy: float = 0.0
    sent_at: float = Field(default=0.0, description="sender's time.time(), for latency")


class WeightsMessage(Message):
    """The global weights at one version. Arrays: ``params`` (float32, ``(num_params,)``)."""

    frame_type = "weights"
    frame_version = 1

    version: int = Field(ge=0)
    model: ModelSpec
    learner_id: str = Field(
        default="",
        max_length=64,
        description="one learner run; when it changes the learner restarted from a checkpoint "
        "and `version` may have gone back: take these weights even if the version is lower",
    )

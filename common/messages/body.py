"""Messages between a ``body`` actor (one simulated snake) and its ``window`` workers."""

from __future__ import annotations

from pydantic import Field

from seasnake.common.codec import Message


class BodyStep(Message):
    """One control step of the body. Arrays: ``states`` (float32, ``(6, 7)``: each window's state).

    ``reward`` is the shared reward of the *previous* step's action (0 at an episode's first
    step); ``done`` marks the step that ends an episode: its ``states`` are the final ones, no
    action is expected, and ``truncated`` says the episode was cut by time (the windows bootstrap
    from that state) rather than terminated. Windows answer other steps with
    :class:`WindowAction` carrying the same ``step``.
    """

    frame_type = "body_step"
    frame_version = 1

    body_id: str = Field(min_length=1, max_length=128)
    episode: int = Field(ge=0)
    step: int = Field(ge=0)
    reward: float = 0.0
    done: bool = False
    truncated: bool = False
    deadline_s: float = Field(default=0.05, gt=0)


class WindowAction(Message):
    """A window worker's chosen increment (0..8, 4 = no change) for one body step."""

    frame_type = "window_action"
    frame_version = 1

    body_id: str = Field(min_length=1, max_length=128)
    window: int = Field(ge=0, lt=64)
    step: int = Field(ge=0)
    action: int = Field(ge=0, lt=9)
    actor_id: str = Field(default="", max_length=128)

"""Messages to and from the replay server: transition inserts and sampling requests."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from seasnake.common.codec import Message


class TransitionBatch(Message):
    """A batch of online transitions from one actor.

    Arrays: the fields of :data:`~seasnake.common.messages.transition.TRANSITION` (their
    dtypes and shape rules are declared there, once), each with B, the batch size, first.
    ``(actor_id, seq)`` makes an insert idempotent: a retry with the same pair is stored once.
    ``error`` is only set in a sample reply that could not be served (then no arrays follow).
    """

    frame_type = "transitions"
    frame_version = 1

    actor_id: str = Field(min_length=1, max_length=128)
    actor_kind: str = Field(default="env", max_length=32)
    env_id: str = Field(default="", max_length=128)
    seq: int = Field(ge=0)
    error: str = Field(default="", max_length=1024)


class InsertAck(Message):
    """Reply to an acknowledged insert: stored (or already stored), or rejected with a reason.

    ``reason`` is a short counter label (``bad_shape``, ``non_finite``, ...), ``detail`` says
    what exactly was wrong; ``count`` is the number of transitions (or trials) stored."""

    frame_type = "insert_ack"
    frame_version = 1

    status: Literal["stored", "duplicate", "rejected"]
    actor_id: str = ""
    seq: int = -1
    count: int = 0
    reason: str = ""
    detail: str = ""


class EpisodeRequest(Message):
    """Ask for K trial episodes of length L for one window (or all windows when ``window`` is None).

    With ``trial``, ``window`` and ``start`` all set, the one named episode is returned
    (deterministic form). Reply: an ``episodes`` frame with arrays ``states`` (K, L, 7),
    ``actions`` (K, L), ``rewards`` (K, L) and per-episode ``trial``/``window``/``start``.
    """

    frame_type = "episode_request"
    frame_version = 1

    count: int = Field(default=1, ge=1, le=4096)
    length: int = Field(default=89, ge=1, le=100_000)
    window: int | None = Field(default=None, ge=0, lt=64)
    source: Literal["hardware", "sim"] | None = None
    controller: str | None = None
    trial: str | None = None
    start: int | None = Field(default=None, ge=0)
    seed: int | None = None
    reward: Literal["progress", "squared", "distance"] = Field(
        default="progress", description="the reward definition (common/window_mdp.py)"
    )
    labels: Literal["resync", "tracker"] = Field(
        default="resync", description="how compliant trials' actions are labelled"
    )


class EpisodeBatch(Message):
    """Reply to :class:`EpisodeRequest`. Arrays: ``states`` (float64, ``(K, L, 7)``), ``actions``
    (int64, ``(K, L)``), ``rewards`` (float64, ``(K, L)``). ``trials``/``windows``/``starts`` name
    each episode; ``error`` is set (and K = 0) when the request cannot be served."""

    frame_type = "episodes"
    frame_version = 1

    trials: list[str] = Field(default_factory=list)
    windows: list[int] = Field(default_factory=list)
    starts: list[int] = Field(default_factory=list)
    error: str = ""


class TransitionRequest(Message):
    """Ask for B uniformly sampled online transitions, optionally filtered.

    Reply: a :class:`TransitionBatch` frame (``actor_id="replay"``) holding the sample."""

    frame_type = "transition_request"
    frame_version = 1

    count: int = Field(default=32, ge=1, le=65_536)
    env_id: str | None = Field(default=None, max_length=128)
    actor_kind: str | None = Field(default=None, max_length=32)
    seed: int | None = None


class TrialUpload(Message):
    """Acknowledged insert of whole trials (recorder actors). Arrays: ``mcap`` (uint8): the bytes
    of a trial database in the project's MCAP trial format. Reply: :class:`InsertAck`."""

    frame_type = "trial_upload"
    frame_version = 1

    actor_id: str = Field(min_length=1, max_length=128)
    seq: int = Field(ge=0)

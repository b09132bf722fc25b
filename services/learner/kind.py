"""The learner-kind seam: what a learning algorithm gives the learner service's wiring.

The service (``service.py``) owns the bus, the inbox, weights publication, checkpoint timing,
status and TensorBoard; a *kind* owns the weights and how they change. ``LearnerSettings.kind``
(``--kind``, ``SEASNAKE_LEARNER_KIND``) picks one from :data:`KINDS`; the A3C gradient learner
(``a3c``) is the default. The full contract is in the package docstring
(:mod:`seasnake.services.learner`).
"""

from __future__ import annotations

import abc
import importlib
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import zenoh

from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket
from seasnake.common.model import ActorCritic, ModelSpec

if TYPE_CHECKING:
    from seasnake.services.learner.settings import LearnerSettings


class Rejected(ValueError):
    """A gradient packet the learner refuses; ``reason`` is its counter label."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class ModelMismatchError(ValueError):
    """A checkpoint of a different network than the one this learner was configured with."""


@dataclass(frozen=True)
class Applied:
    """What one accepted gradient packet did."""

    version: int
    lag: int  # learner versions since the weights it was computed on
    own_lag: int  # the sender's own gradients applied since those weights
    grad_norm: float
    clipped: bool


@dataclass
class LearnerState:
    """What a checkpoint of a kind holds (every value ``torch.load(weights_only=True)``-safe).

    ``model`` is the published network with the current weights (``load_policy`` returns it);
    ``optimizer_state`` is everything else the kind needs to continue exactly (optimizer moments,
    target networks, ...: tensors and plain values); ``counters`` are plain values only.
    """

    model: ActorCritic
    optimizer_state: Mapping[str, Any]
    counters: dict[str, Any] = field(default_factory=dict)


class LearnerKind(abc.ABC):
    """One learning algorithm behind the learner service. See :mod:`seasnake.services.learner`."""

    #: the value of ``LearnerSettings.kind`` that selects this class
    name: ClassVar[str]
    #: True: the service subscribes ``learner/gradients`` and calls :meth:`apply_gradient` for
    #: every decoded packet; False: it calls :meth:`update` in its loop instead
    takes_gradients: ClassVar[bool] = False

    #: the network actors build from the published weights (``WeightsMessage.model``)
    spec: ModelSpec
    #: +1 per update; stamped on the published weights
    version: int
    #: length of the flat published parameter vector
    num_params: int

    @abc.abstractmethod
    def __init__(self, settings: LearnerSettings) -> None:
        """Build the kind from the learner's settings (its own knobs live there too)."""

    @abc.abstractmethod
    def weights(self) -> np.ndarray:
        """The current flat float32 weights to publish; may be a view of live state (the
        service encodes or copies it before the next update)."""

    def apply_gradient(self, packet: GradientPacket, arrays: Mapping[str, np.ndarray]) -> Applied:
        """Check and apply one gradient packet (``takes_gradients`` kinds); raise
        :class:`Rejected` leaving every state untouched when it may not be applied."""
        raise NotImplementedError(f"the {self.name} learner takes no gradients")

    def update(self, stop: threading.Event) -> int:
        """Make progress from the kind's own data (self-driven kinds: sample replay, step the
        optimizer); return the number of updates made (0 when there was nothing to learn from:
        the service then publishes, ticks and calls again). Should return within ~0.25 s."""
        stop.wait(0.25)
        return 0

    def connect(self, session: zenoh.Session, keys: Keys) -> None:  # noqa: B027 - optional
        """Called once the bus is up, before the first :meth:`update` (e.g. to open a replay
        client). Default: nothing."""

    def disconnect(self) -> None:  # noqa: B027 - optional hook
        """Called before the session closes. Default: nothing."""

    @abc.abstractmethod
    def state(self) -> LearnerState:
        """What a checkpoint must hold to continue exactly."""

    @abc.abstractmethod
    def restore(self, payload: Mapping[str, Any]) -> None:
        """Continue from a loaded checkpoint (``common.checkpoints.load_checkpoint``); raise
        :class:`ModelMismatchError` for another network, anything else for an unusable file."""

    def status(self) -> dict[str, Any]:
        """Kind-specific fields for the status document's ``learner`` section."""
        return {}


#: Built-in kinds: name -> "module:Class", imported on use (adding a kind is one line here).
KINDS: dict[str, str] = {
    "a3c": "seasnake.services.learner.a3c_learner:A3CGradientLearner",
    "ddpg": "seasnake.services.learner.replay_learner:ReplayDDPGLearner",
}
_registered: dict[str, type[LearnerKind]] = {}


def register_kind(cls: type[LearnerKind]) -> type[LearnerKind]:
    """Make ``cls`` selectable as ``kind=cls.name`` in this process (a decorator; tests and
    plugins use it, built-in kinds are listed in :data:`KINDS`)."""
    _registered[cls.name] = cls
    return cls


def kind_names() -> list[str]:
    return sorted(set(KINDS) | set(_registered))


def kind_class(name: str) -> type[LearnerKind]:
    """The class selected by ``name``; ``ValueError`` naming the known kinds otherwise."""
    if name in _registered:
        return _registered[name]
    target = KINDS.get(name)
    if target is None:
        raise ValueError(f"unknown learner kind {name!r}; known: {', '.join(kind_names())}")
    module, _, attribute = target.partition(":")
    cls = getattr(importlib.import_module(module), attribute)
    _registered[name] = cls
    return cls


def make_kind(settings: LearnerSettings) -> LearnerKind:
    """A fresh learner of ``settings.kind`` configured from ``settings``."""
    return kind_class(settings.kind)(settings)

"""What a table keeps: one :class:`ItemStore` interface, one store per kind of item.

A :class:`~seasnake.services.replay.tables.Table` composes a store with a sampler and a rate
limiter and never asks what its items are: the store checks an item against its signature,
adds it (saying how many items that made), and reports its size, capacity and evictions. The
sampler reads the store's ``index``.

- :class:`TransitionStore`: blocks of online transitions, a FIFO
  :class:`~seasnake.services.replay.index.TransitionIndex` of
  ``min(max_size, max_bytes // item bytes)`` transitions;
- :class:`TrialStore`: whole trials with their content digests, a
  :class:`~seasnake.services.replay.index.TrialIndex` of at most ``max_size`` steps and
  ``max_bytes`` bytes; a trial already held (by digest or name) adds nothing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np

from seasnake.services.replay.index import TransitionIndex, TrialIndex
from seasnake.services.replay.records import TransitionBlock
from seasnake.services.replay.signature import FieldSpec, Signature

if TYPE_CHECKING:
    from seasnake.common.trial_db import Trial

Item = TypeVar("Item", contravariant=True)

#: A trial and its content digest: the item of a :class:`TrialStore`.
TrialItem = tuple["Trial", str]

#: What the episode table checks of every inserted trial, per step: the six windows' states.
EPISODE_SIGNATURE = Signature(
    {
        "window_states": FieldSpec("<f8", (6, 7)),
        "logged_actions": FieldSpec("<i8", (6,), np.zeros(6, "<i8"), np.full(6, 8, "<i8")),
    },
    source="declared",
)


class ItemStore(Protocol[Item]):
    """The items of one table, bounded in items (``max_size``) and bytes (``max_bytes``)."""

    signature: Signature
    max_size: int
    max_bytes: int
    #: bytes of one item, as far as ``max_bytes`` is concerned
    item_bytes: int

    @property
    def index(self) -> Any:
        """What the table's sampler draws from."""

    @property
    def capacity(self) -> int:
        """The bound the store keeps (in its own unit: transitions, or trial steps)."""

    @property
    def max_items(self) -> int | None:
        """The most items it can ever hold at once (``None``: not known ahead)."""

    @property
    def size(self) -> int:
        """Items held now."""

    @property
    def evicted(self) -> int:
        """Items that left for the capacity (their files stay)."""

    def check(self, item: Item) -> None:
        """Raise ``FrameError`` unless ``item`` matches the signature."""

    def add(self, item: Item) -> int:
        """Hold a checked item; return the items it added (0: held already)."""

    def status(self) -> dict[str, Any]:
        """What the table's status adds for this store (``bytes``, ...)."""


class TransitionStore:
    """Online transitions: blocks appended to a FIFO index of at most :attr:`capacity` rows."""

    def __init__(self, signature: Signature, max_size: int, max_bytes: int) -> None:
        self.signature = signature
        self.max_size = max_size
        self.max_bytes = max_bytes
        self.item_bytes = signature.item_bytes
        self.index = TransitionIndex(max(1, min(max_size, max_bytes // max(1, self.item_bytes))))
        self.capacity = self.max_items = self.index.capacity

    @property
    def size(self) -> int:
        return self.index.size

    @property
    def evicted(self) -> int:
        return self.index.evicted

    def check(self, item: TransitionBlock) -> None:
        self.signature.check(item.arrays)

    def add(self, item: TransitionBlock) -> int:
        self.index.add(item)
        return item.count

    def status(self) -> dict[str, Any]:
        return {"bytes": self.index.size * self.item_bytes}


class TrialStore:
    """Trials by name and content digest, at most ``max_size`` steps and ``max_bytes`` bytes."""

    item_bytes = 1  # a trial's bytes are counted as it arrives

    def __init__(
        self, max_size: int, max_bytes: int, signature: Signature = EPISODE_SIGNATURE
    ) -> None:
        self.signature = signature
        self.max_size = max_size
        self.max_bytes = max_bytes
        self.index = TrialIndex(max_steps=max_size, max_bytes=max_bytes)

    @property
    def capacity(self) -> int:
        return self.max_size

    @property
    def max_items(self) -> None:
        return None  # trials differ in length: the bound is in steps

    @property
    def size(self) -> int:
        return len(self.index)

    @property
    def evicted(self) -> int:
        return self.index.evicted

    def holds(self, trial: Trial, digest: str) -> bool:
        """Whether this trial, or another of its name, was ever stored."""
        return self.index.has_digest(digest) or self.index.has_name(trial.name)

    def check(self, item: TrialItem) -> None:
        trial = item[0]
        fields = self.signature.fields
        fields["window_states"].check("window_states", trial.window_states, trial.steps)
        if trial.logged_actions is not None:
            fields["logged_actions"].check("logged_actions", trial.logged_actions, trial.steps)

    def add(self, item: TrialItem) -> int:
        trial, digest = item
        if self.holds(trial, digest):
            return 0
        self.index.add(trial, digest)
        return 1

    def status(self) -> dict[str, Any]:
        return {"steps": self.index.steps, "bytes": self.index.nbytes}

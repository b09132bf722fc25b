"""In-memory sampling indexes: online transitions (bounded, FIFO) and trials (by name, digest).

The files are the record of everything; an index is what sampling looks at. The transition
index holds at most ``capacity`` transitions: when an insert overflows it the oldest leave
first (Reverb's FIFO remover), while their files stay on disk.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from seasnake.services.replay.records import TransitionBlock

if TYPE_CHECKING:
    from seasnake.common.trial_db import Trial


class SampleError(ValueError):
    """A sample request that the index cannot serve (the reason goes into the reply)."""


class RingColumns:
    """The transitions of one (env id, actor kind): one growable ring buffer per array.

    Rows are appended at the tail and leave from the head; sampling is one fancy-index per
    array, whatever the number of inserts the rows came from.
    """

    def __init__(self, first: TransitionBlock, limit: int | None = None) -> None:
        self.spec = {name: (a.shape[1:], a.dtype) for name, a in first.arrays.items()}
        self.limit = limit  # the most rows it holds between an append and the eviction after it
        self.head = 0
        self.size = 0
        # with a limit the columns are reserved at once: np.empty's pages cost no memory until
        # rows are written, and the ring never grows (a growth holds old and new columns)
        rows = limit or 0
        self._columns = {
            name: np.empty((rows, *shape), dtype=dtype)
            for name, (shape, dtype) in self.spec.items()
        }

    @property
    def allocated(self) -> int:
        return len(next(iter(self._columns.values())))

    def _grow(self, needed: int) -> None:
        doubled = max(2 * self.allocated, 1024)
        rows = max(needed, min(doubled, self.limit) if self.limit is not None else doubled)
        in_order = self._rows(np.arange(self.size))
        for name, column in self._columns.items():
            grown = np.empty((rows, *column.shape[1:]), dtype=column.dtype)
            grown[: self.size] = column[in_order]
            self._columns[name] = grown
        self.head = 0

    def _rows(self, positions: np.ndarray) -> np.ndarray:
        return (self.head + positions) % max(self.allocated, 1)

    def append(self, block: TransitionBlock) -> None:
        count = block.count
        if self.size + count > self.allocated:
            self._grow(self.size + count)
        rows = self._rows(np.arange(self.size, self.size + count))
        for name, column in self._columns.items():
            column[rows] = block.arrays[name]
        self.size += count

    def drop_oldest(self, count: int) -> None:
        self.head = (self.head + count) % max(self.allocated, 1)
        self.size -= count

    def take(self, positions: np.ndarray) -> dict[str, np.ndarray]:
        rows = self._rows(positions)
        return {name: column[rows] for name, column in self._columns.items()}


class TransitionIndex:
    """The online transitions available for sampling, oldest first, at most ``capacity``.

    Rows live in one :class:`RingColumns` per (env id, actor kind); a FIFO of (group, count)
    remembers the global insertion order, so the oldest rows leave first across groups.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._groups: dict[tuple[str, str], RingColumns] = {}
        self._order: deque[list] = deque()  # [group key, rows still indexed], oldest first
        self.size = 0
        self.evicted = 0

    def add(self, block: TransitionBlock) -> None:
        key = (block.env_id, block.actor_kind)
        group = self._groups.get(key)
        if group is None:
            group = self._groups[key] = RingColumns(block, limit=self.capacity + block.count)
        elif any(
            block.arrays[name].shape[1:] != shape or block.arrays[name].dtype != dtype
            for name, (shape, dtype) in group.spec.items()
        ):
            raise SampleError(f"batch shapes differ from the stored ones of {key}")
        group.append(block)
        self._order.append([key, block.count])
        self.size += block.count
        while self.size > self.capacity:
            oldest = self._order[0]
            drop = min(oldest[1], self.size - self.capacity)
            self._groups[oldest[0]].drop_oldest(drop)
            oldest[1] -= drop
            if oldest[1] == 0:
                self._order.popleft()
                if self._groups[oldest[0]].size == 0 and oldest[0] != key:
                    del self._groups[oldest[0]]  # free the memory of a group that went idle
            self.size -= drop
            self.evicted += drop

    def _select(self, env_id: str | None, actor_kind: str | None) -> list[RingColumns]:
        return [
            group
            for (group_env, group_kind), group in self._groups.items()
            if group.size
            and (env_id is None or group_env == env_id)
            and (actor_kind is None or group_kind == actor_kind)
        ]

    def matching_size(self, env_id: str | None = None, actor_kind: str | None = None) -> int:
        return sum(group.size for group in self._select(env_id, actor_kind))

    def sample(
        self,
        count: int,
        rng: np.random.Generator,
        env_id: str | None = None,
        actor_kind: str | None = None,
        max_bytes: int | None = None,
    ) -> dict[str, np.ndarray]:
        """``count`` transitions drawn uniformly (with replacement) from the matching ones."""
        groups = self._select(env_id, actor_kind)
        if not groups:
            raise SampleError("no transitions match the filter")
        if any(group.spec != groups[0].spec for group in groups[1:]):
            raise SampleError("matching transitions differ in shape or dtype; filter by env_id")
        row_bytes = sum(
            int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
            for shape, dtype in groups[0].spec.values()
        )
        if max_bytes is not None and count * row_bytes > max_bytes:
            raise SampleError(f"{count} transitions of {row_bytes} bytes exceed {max_bytes} bytes")
        ends = np.cumsum([group.size for group in groups])
        picks = rng.integers(0, int(ends[-1]), size=count)
        which = np.searchsorted(ends, picks, side="right")
        starts = ends - np.array([group.size for group in groups])
        out = {
            name: np.empty((count, *shape), dtype=dtype)
            for name, (shape, dtype) in groups[0].spec.items()
        }
        for number, group in enumerate(groups):
            mask = which == number
            if mask.any():
                for name, rows in group.take(picks[mask] - starts[number]).items():
                    out[name][mask] = rows
        return out


@dataclass
class TrialEntry:
    trial: Trial
    digest: str
    nbytes: int


def trial_bytes(trial: Trial) -> int:
    """Memory the per-step arrays of ``trial`` take (what a table's byte capacity counts)."""
    arrays = [trial.tau_ext, trial.shape_force, trial.angles, trial.phase, trial.position,
              trial.desired_shape, trial.window_states, trial.logged_actions]  # fmt: skip
    return sum(int(array.nbytes) for array in arrays if array is not None)


class TrialIndex:
    """Trials by name with their valid episode starts, oldest leaving first beyond ``max_steps``
    steps or ``max_bytes`` bytes (their files stay). Every trial ever stored is remembered by
    content digest and name, so an evicted trial's re-upload is still recognised as stored."""

    def __init__(self, max_steps: int | None = None, max_bytes: int | None = None) -> None:
        self.max_steps = max_steps
        self.max_bytes = max_bytes
        self._by_name: dict[str, TrialEntry] = {}  # insertion order: oldest first
        self._digests: set[str] = set()
        self._names: set[str] = set()
        self._starts: dict[tuple[str, int], np.ndarray] = {}
        self.steps = 0
        self.nbytes = 0
        self.evicted = 0

    def __len__(self) -> int:
        return len(self._by_name)

    def has_digest(self, digest: str) -> bool:
        return digest in self._digests

    def has_name(self, name: str) -> bool:
        return name in self._names

    def add(self, trial: Trial, digest: str) -> None:
        entry = TrialEntry(trial, digest, trial_bytes(trial))
        self._by_name[trial.name] = entry
        self._digests.add(digest)
        self._names.add(trial.name)
        self.steps += trial.steps
        self.nbytes += entry.nbytes
        while len(self._by_name) > 1 and (
            (self.max_steps is not None and self.steps > self.max_steps)
            or (self.max_bytes is not None and self.nbytes > self.max_bytes)
        ):
            name = next(iter(self._by_name))
            oldest = self._by_name.pop(name)
            self.steps -= oldest.trial.steps
            self.nbytes -= oldest.nbytes
            self.evicted += 1
            for key in [key for key in self._starts if key[0] == name]:
                del self._starts[key]

    def get(self, name: str) -> Trial:
        try:
            return self._by_name[name].trial
        except KeyError:
            evicted = " (evicted by the table's capacity)" if name in self._names else ""
            raise SampleError(f"no trial named {name!r}{evicted}") from None

    def select(self, source: str | None = None, controller: str | None = None) -> list[Trial]:
        return [
            entry.trial
            for entry in self._by_name.values()
            if (source is None or entry.trial.source == source)
            and (controller is None or entry.trial.controller == controller)
        ]

    def valid_starts(self, trial: Trial, length: int) -> np.ndarray:
        """The starts of every episode of ``length`` that needs no missing position (cached)."""
        key = (trial.name, length)
        if key not in self._starts:
            from seasnake.common.window_mdp import valid_starts

            self._starts[key] = np.asarray(valid_starts(trial, length=length), dtype=np.int64)
        return self._starts[key]

    def names(self) -> list[str]:
        return list(self._by_name)

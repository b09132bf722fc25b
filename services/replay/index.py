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

from services.replay.records import ARRAY_NAMES, TransitionBlock

if TYPE_CHECKING:
    from common.trial_db import Trial


class SampleError(ValueError):
    """A sample request that the index cannot serve (the reason goes into the reply)."""


class TransitionIndex:
    """The online transitions available for sampling, oldest first, at most ``capacity``."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._blocks: deque[TransitionBlock] = deque()
        self.size = 0
        self.evicted = 0

    def add(self, block: TransitionBlock) -> None:
        self._blocks.append(block)
        self.size += block.count
        while self.size > self.capacity:
            oldest = self._blocks[0]
            excess = self.size - self.capacity
            if oldest.count <= excess:
                self._blocks.popleft()
                self.size -= oldest.count
                self.evicted += oldest.count
            else:
                oldest.arrays = {name: array[excess:] for name, array in oldest.arrays.items()}
                self.size -= excess
                self.evicted += excess

    def matching_size(self, env_id: str | None = None, actor_kind: str | None = None) -> int:
        return sum(block.count for block in self._select(env_id, actor_kind))

    def _select(self, env_id: str | None, actor_kind: str | None) -> list[TransitionBlock]:
        return [
            block
            for block in self._blocks
            if (env_id is None or block.env_id == env_id)
            and (actor_kind is None or block.actor_kind == actor_kind)
        ]

    def sample(
        self,
        count: int,
        rng: np.random.Generator,
        env_id: str | None = None,
        actor_kind: str | None = None,
        max_bytes: int | None = None,
    ) -> dict[str, np.ndarray]:
        """``count`` transitions drawn uniformly (with replacement) from the matching ones."""
        blocks = self._select(env_id, actor_kind)
        if not blocks:
            raise SampleError("no transitions match the filter")
        first = blocks[0].arrays
        row_bytes = sum(array[:1].nbytes for array in first.values())
        if max_bytes is not None and count * row_bytes > max_bytes:
            raise SampleError(f"{count} transitions of {row_bytes} bytes exceed {max_bytes} bytes")
        for block in blocks[1:]:
            for name in ARRAY_NAMES:
                got, want = block.arrays[name], first[name]
                if got.shape[1:] != want.shape[1:] or got.dtype != want.dtype:
                    raise SampleError(
                        f"matching transitions differ in {name} shape or dtype; filter by env_id"
                    )
        ends = np.cumsum([block.count for block in blocks])
        picks = np.sort(rng.integers(0, int(ends[-1]), size=count))
        which = np.searchsorted(ends, picks, side="right")
        starts = ends - np.array([block.count for block in blocks])
        parts: dict[str, list[np.ndarray]] = {name: [] for name in ARRAY_NAMES}
        for block_number in np.unique(which):
            rows = picks[which == block_number] - starts[block_number]
            for name in ARRAY_NAMES:
                parts[name].append(blocks[block_number].arrays[name][rows])
        order = rng.permutation(count)
        return {name: np.concatenate(parts[name])[order] for name in ARRAY_NAMES}


@dataclass
class TrialEntry:
    trial: Trial
    digest: str


class TrialIndex:
    """Trials by name, each stored once by content digest, with their valid episode starts."""

    def __init__(self) -> None:
        self._by_name: dict[str, TrialEntry] = {}
        self._digests: set[str] = set()
        self._starts: dict[tuple[str, int], np.ndarray] = {}
        self.steps = 0

    def __len__(self) -> int:
        return len(self._by_name)

    def has_digest(self, digest: str) -> bool:
        return digest in self._digests

    def has_name(self, name: str) -> bool:
        return name in self._by_name

    def add(self, trial: Trial, digest: str) -> None:
        self._by_name[trial.name] = TrialEntry(trial, digest)
        self._digests.add(digest)
        self.steps += trial.steps

    def get(self, name: str) -> Trial:
        try:
            return self._by_name[name].trial
        except KeyError:
            raise SampleError(f"no trial named {name!r}") from None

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
            from common.window_mdp import valid_starts

            self._starts[key] = np.asarray(valid_starts(trial, length=length), dtype=np.int64)
        return self._starts[key]

    def names(self) -> list[str]:
        return list(self._by_name)

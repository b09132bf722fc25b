"""The idempotency set of inserts: which ``(actor_id, seq)`` pairs are already stored.

Actors number their batches consecutively from wherever they start (``sequence_start()`` is a
clock reading, not 0), so per actor it keeps the stored seqs as sorted, disjoint runs
``[start, end)``: an in-order sender is one run however long it streams, and out-of-order or
lost batches only add runs. Memory stays proportional to the number of actors and gaps, not to
the number of inserts; the set is rebuilt from the segments on every start, so idempotency
survives restarts.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field


@dataclass
class _Runs:
    """Sorted, disjoint, non-adjacent half-open runs of seqs."""

    starts: list[int] = field(default_factory=list)
    ends: list[int] = field(default_factory=list)

    def find(self, seq: int) -> int:
        """Index of the run holding ``seq``, or -1."""
        i = bisect_right(self.starts, seq) - 1
        return i if i >= 0 and seq < self.ends[i] else -1


class SeenKeys:
    """A set of ``(actor_id, seq)`` compacted per actor into runs of consecutive seqs."""

    def __init__(self) -> None:
        self._actors: dict[str, _Runs] = {}

    def __contains__(self, key: tuple[str, int]) -> bool:
        actor, seq = key
        runs = self._actors.get(actor)
        return runs is not None and runs.find(seq) >= 0

    def add(self, key: tuple[str, int]) -> None:
        actor, seq = key
        runs = self._actors.setdefault(actor, _Runs())
        i = bisect_right(runs.starts, seq) - 1  # the run starting at or before seq
        if i >= 0 and seq < runs.ends[i]:
            return
        joins_left = i >= 0 and runs.ends[i] == seq
        joins_right = i + 1 < len(runs.starts) and runs.starts[i + 1] == seq + 1
        if joins_left and joins_right:
            runs.ends[i] = runs.ends.pop(i + 1)
            del runs.starts[i + 1]
        elif joins_left:
            runs.ends[i] = seq + 1
        elif joins_right:
            runs.starts[i + 1] = seq
        else:
            runs.starts.insert(i + 1, seq)
            runs.ends.insert(i + 1, seq + 1)

    def discard(self, key: tuple[str, int]) -> None:
        """Forget a key (an insert whose write failed), splitting its run when needed."""
        actor, seq = key
        runs = self._actors.get(actor)
        if runs is None:
            return
        i = runs.find(seq)
        if i < 0:
            return
        start, end = runs.starts[i], runs.ends[i]
        if start == seq and end == seq + 1:
            del runs.starts[i], runs.ends[i]
        elif start == seq:
            runs.starts[i] = seq + 1
        elif end == seq + 1:
            runs.ends[i] = seq
        else:
            runs.ends[i] = seq
            runs.starts.insert(i + 1, seq + 1)
            runs.ends.insert(i + 1, end)

    def __len__(self) -> int:
        return sum(
            end - start
            for runs in self._actors.values()
            for start, end in zip(runs.starts, runs.ends, strict=True)
        )

    def runs(self, actor: str) -> int:
        """How many runs ``actor``'s seqs take (1 for an in-order sender): its memory cost."""
        runs = self._actors.get(actor)
        return 0 if runs is None else len(runs.starts)

    @property
    def actors(self) -> int:
        return len(self._actors)

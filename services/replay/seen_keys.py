"""The idempotency set of inserts: which ``(actor_id, seq)`` pairs are already stored.

Actors number their batches 0, 1, 2, ...; so per actor it keeps a *floor* (every seq below it is
stored) and only the seqs above it that arrived out of order. Memory stays proportional to the
number of actors and gaps, not to the number of inserts; the set is rebuilt from the segments on
every start, so idempotency survives restarts.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class _ActorSeqs:
    floor: int = 0
    above: set[int] = field(default_factory=set)


class SeenKeys:
    """A set of ``(actor_id, seq)`` compacted per actor."""

    def __init__(self) -> None:
        self._actors: dict[str, _ActorSeqs] = {}

    def __contains__(self, key: tuple[str, int]) -> bool:
        actor, seq = key
        seqs = self._actors.get(actor)
        return seqs is not None and (seq < seqs.floor or seq in seqs.above)

    def add(self, key: tuple[str, int]) -> None:
        actor, seq = key
        seqs = self._actors.setdefault(actor, _ActorSeqs())
        if seq < seqs.floor:
            return
        seqs.above.add(seq)
        while seqs.floor in seqs.above:
            seqs.above.remove(seqs.floor)
            seqs.floor += 1

    def discard(self, key: tuple[str, int]) -> None:
        """Forget a key (an insert whose write failed): only keys above the floor can go, so the
        floor is lowered to just below it when needed."""
        actor, seq = key
        seqs = self._actors.get(actor)
        if seqs is None:
            return
        if seq in seqs.above:
            seqs.above.remove(seq)
        elif seq < seqs.floor:
            seqs.above.update(range(seq + 1, seqs.floor))
            seqs.floor = seq

    def __len__(self) -> int:
        return sum(seqs.floor + len(seqs.above) for seqs in self._actors.values())

    @property
    def actors(self) -> int:
        return len(self._actors)

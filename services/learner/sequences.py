"""Which ``(actor_id, seq)`` pairs the learner has applied, in bounded memory.

Each actor gets a floor (every seq below it counts as seen) and the set of seen seqs at or above
it. In-order senders keep the set empty because the floor simply advances; out-of-order seqs
are remembered until the set grows past ``window``, when the oldest are folded into the floor
(so a very late straggler is refused rather than risked twice). The number of actors is
bounded too: the least recently active is forgotten first.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any


class _ActorSeqs:
    __slots__ = ("floor", "seen")

    def __init__(self, floor: int = 0, seen: set[int] | None = None) -> None:
        self.floor = floor
        self.seen = seen or set()


class SeenSequences:
    """A per-actor seen-set with a high-watermark floor."""

    def __init__(self, window: int = 1024, max_actors: int = 10_000) -> None:
        self.window = window
        self.max_actors = max_actors
        self._actors: OrderedDict[str, _ActorSeqs] = OrderedDict()

    def __len__(self) -> int:
        return len(self._actors)

    def seen(self, actor_id: str, seq: int) -> bool:
        """True when ``(actor_id, seq)`` was already applied (or is older than remembered)."""
        record = self._actors.get(actor_id)
        return record is not None and (seq < record.floor or seq in record.seen)

    def add(self, actor_id: str, seq: int) -> None:
        """Remember ``(actor_id, seq)`` as applied."""
        record = self._actors.get(actor_id)
        if record is None:
            record = self._actors[actor_id] = _ActorSeqs()
            if len(self._actors) > self.max_actors:
                self._actors.popitem(last=False)
        else:
            self._actors.move_to_end(actor_id)
        if seq < record.floor:
            return
        record.seen.add(seq)
        while record.floor in record.seen:
            record.seen.discard(record.floor)
            record.floor += 1
        if len(record.seen) > self.window:
            ordered = sorted(record.seen)
            keep = ordered[len(ordered) - self.window // 2 :]
            record.floor = keep[0]
            record.seen = set(keep)

    def high_watermark(self, actor_id: str) -> int | None:
        """The highest seq applied for ``actor_id`` (``None`` if never seen)."""
        record = self._actors.get(actor_id)
        if record is None:
            return None
        return max(record.seen) if record.seen else record.floor - 1

    def state_dict(self) -> dict[str, Any]:
        """Plain values for a checkpoint: ``{actor_id: [floor, [seqs...]]}``."""
        return {aid: [r.floor, sorted(r.seen)] for aid, r in self._actors.items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._actors.clear()
        for actor_id, (floor, seqs) in state.items():
            self._actors[str(actor_id)] = _ActorSeqs(int(floor), {int(s) for s in seqs})

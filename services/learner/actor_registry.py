"""Who is training: actors known from their liveliness tokens and from the packets they send.

An actor declares the token ``Keys.actor_alive(actor_id)`` while it runs; Zenoh withdraws it
when the actor leaves or its session dies, so ``alive`` needs no heartbeat of our own. Packet
statistics (env steps, episodes, returns) come from the gradient headers. The registry is
bounded: beyond ``max_actors`` the least recently seen actor that is not alive is forgotten.

**Missing frames.** An actor numbers its gradients ``seq``, ``seq + 1``, ... (from the
microsecond clock at its start, ``common/messages.sequence_start``), so a gap between two of
its packets that the learner decoded is frames that never got here: dropped by the router's
rate limit (``RouterSettings.max_gradient_rate``), lost to a sender's DROP congestion control,
or refused unread (``too_large``, undecodable). Frames the learner dropped itself for a full
queue (``dropped``) are not missing: each is taken off a gap. A peer picks its own seqs, so one
gap counts at most ``max_gap`` frames (the learner passes its ``actor_queue``, 1,024): a jump
beyond that, forward or back, is taken as a new numbering (an actor restarted under the same id
starts at the clock, millions of seqs on; a peer writing 10**18), counted in ``renumbered`` and
not as missing. A seq at or below the newest (a late or repeated frame) counts nothing; a late
one was counted when the newer one came and stays counted (Zenoh keeps the order of one link,
so only a reconnect can reorder). ``missing`` is exact when every gap stays within ``max_gap``
and each frame the learner dropped was followed by one it decoded; otherwise it is low.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from seasnake.common.messages.learner import GradientPacket


@dataclass
class ActorRecord:
    id: str
    kind: str = "unknown"
    alive: bool = False
    joined_at: float | None = None
    left_at: float | None = None
    last_seen: float | None = None
    packets: int = 0
    applied: int = 0
    rejected: int = 0
    dropped: int = 0  # frames refused unread: this actor's queue was full (queue_full)
    missing: int = 0  # frames that never arrived: gaps in its seqs (module docstring)
    renumbered: int = 0  # seq jumps beyond max_gap: a new numbering, not counted as missing
    last_seq: int | None = None  # the newest seq decoded
    unmatched_drops: int = 0  # dropped frames no seq gap has accounted for yet
    env_steps: int = 0
    episodes: int = 0
    returns: deque[float] = field(default_factory=lambda: deque(maxlen=100))

    def as_dict(self, total_applied: int = 0, recent_share: float = 0.0) -> dict[str, Any]:
        mean = sum(self.returns) / len(self.returns) if self.returns else None
        return {
            "id": self.id,
            "kind": self.kind,
            "alive": self.alive,
            "joined_at": self.joined_at,
            "left_at": self.left_at,
            "last_seen": self.last_seen,
            "packets": self.packets,
            "applied": self.applied,
            "rejected": self.rejected,
            "dropped": self.dropped,
            "missing": self.missing,
            "renumbered": self.renumbered,
            "share": round(self.applied / total_applied, 4) if total_applied else 0.0,
            "recent_share": recent_share,
            "env_steps": self.env_steps,
            "episodes": self.episodes,
            "mean_return": mean,
        }


class ActorRegistry:
    """Actors by id, updated from liveliness events and packet headers."""

    def __init__(self, max_actors: int = 1024, max_gap: int = 1024) -> None:
        self.max_actors = max_actors
        self.max_gap = max_gap
        self._actors: dict[str, ActorRecord] = {}

    def __len__(self) -> int:
        return len(self._actors)

    def _record(self, actor_id: str) -> ActorRecord:
        record = self._actors.get(actor_id)
        if record is None:
            self._evict()
            record = self._actors[actor_id] = ActorRecord(id=actor_id)
        return record

    def _evict(self) -> None:
        """Make room for one more record by forgetting the stalest departed actor."""
        if len(self._actors) < self.max_actors:
            return
        gone = [r for r in self._actors.values() if not r.alive]
        if gone:
            oldest = min(gone, key=lambda r: max(r.last_seen or 0.0, r.left_at or 0.0))
            del self._actors[oldest.id]

    def joined(self, actor_id: str, now: float | None = None) -> None:
        record = self._record(actor_id)
        record.alive = True
        record.joined_at = now or time.time()
        record.left_at = None

    def left(self, actor_id: str, now: float | None = None) -> None:
        record = self._record(actor_id)
        record.alive = False
        record.left_at = now or time.time()

    def packet(self, packet: GradientPacket, applied: bool, now: float | None = None) -> int:
        """Account one decoded packet; only applied ones count toward steps and returns. Returns
        how many of the actor's frames before it are newly known to be missing."""
        record = self._record(packet.actor_id)
        record.kind = packet.actor_kind or record.kind
        record.last_seen = now or time.time()
        record.packets += 1
        missing = self._gap(record, packet.seq)
        if not applied:
            record.rejected += 1
            return missing
        record.applied += 1
        record.env_steps += packet.env_steps
        record.episodes += packet.episodes
        record.returns.extend(r for r in packet.episode_returns if math.isfinite(r))
        return missing

    def _gap(self, record: ActorRecord, seq: int) -> int:
        """The frames between the actor's newest decoded seq and ``seq`` that never arrived
        (module docstring); moves the newest seq on."""
        last = record.last_seq
        if last is not None and last - self.max_gap <= seq <= last:
            return 0  # a late or repeated frame: counts nothing, the newest stays
        record.last_seq = seq
        if last is None:
            return 0  # its first frame: nothing to compare with
        gap = seq - last - 1
        if not 0 <= gap <= self.max_gap:
            record.renumbered += 1  # far ahead or far back: a new numbering
            return 0
        # the frames the learner dropped itself lie in some gap, but a drop can be counted
        # before the gap it lies in is seen (frames wait in the queue before they are decoded),
        # so unmatched drops carry over: no dropped frame is ever counted missing
        matched = min(gap, record.unmatched_drops)
        record.unmatched_drops -= matched
        missing = gap - matched
        record.missing += missing
        return missing

    def dropped(self, actor_id: str) -> None:
        """One frame of ``actor_id`` refused unread (its queue was full)."""
        record = self._record(actor_id)
        record.dropped += 1
        record.unmatched_drops += 1

    def snapshot(self, shares: dict[str, float] | None = None) -> list[dict[str, Any]]:
        """Actors as plain dicts, alive ones first, then by id. ``share``: of all applied
        gradients; ``recent_share``: of the frames the inbox handed out lately (``shares``)."""
        total = sum(r.applied for r in self._actors.values())
        shares = shares or {}
        return [
            r.as_dict(total, shares.get(r.id, 0.0))
            for r in sorted(self._actors.values(), key=lambda r: (not r.alive, r.id))
        ]

"""Who is training: actors known from their liveliness tokens and from the packets they send.

An actor declares the token ``Keys.actor_alive(actor_id)`` while it runs; Zenoh withdraws it
when the actor leaves or its session dies, so ``alive`` needs no heartbeat of our own. Packet
statistics (env steps, episodes, returns) come from the gradient headers. The registry is
bounded: beyond ``max_actors`` the least recently seen actor that is not alive is forgotten.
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
            "share": round(self.applied / total_applied, 4) if total_applied else 0.0,
            "recent_share": recent_share,
            "env_steps": self.env_steps,
            "episodes": self.episodes,
            "mean_return": mean,
        }


class ActorRegistry:
    """Actors by id, updated from liveliness events and packet headers."""

    def __init__(self, max_actors: int = 1024) -> None:
        self.max_actors = max_actors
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

    def packet(self, packet: GradientPacket, applied: bool, now: float | None = None) -> None:
        """Account one decoded packet; only applied ones count toward steps and returns."""
        record = self._record(packet.actor_id)
        record.kind = packet.actor_kind or record.kind
        record.last_seen = now or time.time()
        record.packets += 1
        if not applied:
            record.rejected += 1
            return
        record.applied += 1
        record.env_steps += packet.env_steps
        record.episodes += packet.episodes
        record.returns.extend(r for r in packet.episode_returns if math.isfinite(r))

    def dropped(self, actor_id: str) -> None:
        """One frame of ``actor_id`` refused unread (its queue was full)."""
        self._record(actor_id).dropped += 1

    def snapshot(self, shares: dict[str, float] | None = None) -> list[dict[str, Any]]:
        """Actors as plain dicts, alive ones first, then by id. ``share``: of all applied
        gradients; ``recent_share``: of the frames the inbox handed out lately (``shares``)."""
        total = sum(r.applied for r in self._actors.values())
        shares = shares or {}
        return [
            r.as_dict(total, shares.get(r.id, 0.0))
            for r in sorted(self._actors.values(), key=lambda r: (not r.alive, r.id))
        ]

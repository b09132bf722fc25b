"""The session's live numbers: the learner's status plus what the actors' gradients report.

The launcher asks ``Keys.learner_status`` for the version, the update count and the actors, and
listens to ``learner/gradients`` itself (headers only matter) for episode returns and env steps,
so the status line shows learning progress whatever the learner chooses to report.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import zenoh

from seasnake.common.access_policy import sender_matches
from seasnake.common.bus import query_json
from seasnake.common.codec import FrameError, decode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket


@dataclass
class Snapshot:
    elapsed_s: float
    version: int | None
    updates_per_s: float | None
    actors: int | None
    mean_return: float | None
    episodes: int
    env_steps: int
    status: dict[str, Any] | None


def _actor_count(status: dict[str, Any]) -> int | None:
    """Actors alive now: ``actors_alive``, else the alive entries of ``actors``."""
    if isinstance(status.get("actors_alive"), int):
        return status["actors_alive"]
    actors = status.get("actors")
    if isinstance(actors, int):
        return actors
    if isinstance(actors, list):
        return sum(1 for a in actors if not isinstance(a, dict) or a.get("alive", True))
    return None


class SessionMonitor:
    """Follows one namespace's learner status and gradient stream."""

    def __init__(self, session: zenoh.Session, keys: Keys, window: int = 20) -> None:
        self._session = session
        self._keys = keys
        self._lock = threading.Lock()
        self._returns: deque[float] = deque(maxlen=window)
        self.episodes = 0
        self.env_steps = 0
        self.gradients = 0
        self.bad_frames = 0
        self._started = time.monotonic()
        self._last: tuple[float, int] | None = None
        self._rate: float | None = None
        self.status: dict[str, Any] | None = None
        self._subscriber = session.declare_subscriber(keys.learner_gradients, self._on_gradient)

    def _on_gradient(self, sample: zenoh.Sample) -> None:
        try:
            packet, _ = decode(sample.payload.to_bytes(), GradientPacket)
        except FrameError:
            self.bad_frames += 1
            return
        if not sender_matches(sample.key_expr, packet.actor_id):  # as the learner rejects it
            self.bad_frames += 1
            return
        with self._lock:
            self.gradients += 1
            self.env_steps += packet.env_steps
            self.episodes += len(packet.episode_returns)
            self._returns.extend(packet.episode_returns)

    @property
    def mean_return(self) -> float | None:
        with self._lock:
            return sum(self._returns) / len(self._returns) if self._returns else None

    def poll(self, timeout: float = 1.0) -> Snapshot:
        """Ask the learner for its status now and return the current numbers."""
        status = query_json(self._session, self._keys.learner_status, timeout=timeout)
        now = time.monotonic()
        version = updates = None
        if isinstance(status, dict):
            self.status = status
            version = status.get("version") if isinstance(status.get("version"), int) else None
            updates = status.get("updates") if isinstance(status.get("updates"), int) else version
        if updates is not None:
            if self._last is not None and now > self._last[0]:
                self._rate = (updates - self._last[1]) / (now - self._last[0])
            self._last = (now, updates)
        return Snapshot(
            elapsed_s=now - self._started,
            version=version,
            updates_per_s=self._rate,
            actors=_actor_count(status) if isinstance(status, dict) else None,
            mean_return=self.mean_return,
            episodes=self.episodes,
            env_steps=self.env_steps,
            status=status if isinstance(status, dict) else None,
        )

    def close(self) -> None:
        self._subscriber.undeclare()


def status_line(snapshot: Snapshot, duration: float | None = None) -> str:
    """One line: time, version, updates/s, actors, mean return (what the README shows)."""

    def fmt(value: float | int | None, spec: str) -> str:
        return "-" if value is None else format(value, spec)

    clock = f"{snapshot.elapsed_s:5.0f}s" + (f"/{duration:.0f}s" if duration else "")
    return (
        f"[{clock}] version {fmt(snapshot.version, 'd')} | "
        f"{fmt(snapshot.updates_per_s, '.1f')} updates/s | actors {fmt(snapshot.actors, 'd')} | "
        f"mean return {fmt(snapshot.mean_return, '.1f')} ({snapshot.episodes} episodes, "
        f"{snapshot.env_steps} steps)"
    )

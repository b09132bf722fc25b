"""The learner's counters and recent-window statistics, and the JSON status built from them.

The status document is the learner's public face (``Keys.learner_status``): the CLI, the
session supervisor and any plain Zenoh client read it, so its top-level names are a contract:
``version, updates, updates_per_s, gradients {received, applied, rejected {reason: n},
missing, queued}, staleness, latency_ms, actors, mean_episode_return, losses {policy, value,
entropy}, checkpoint {path, time, version}, uptime_s, config``.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from typing import Any

import numpy as np

from seasnake.common.messages.learner import GradientPacket

RECENT = 1000


def _summary(values: deque[float], scale: float = 1.0) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "mean": None, "p50": None, "p99": None, "max": None}
    array = np.fromiter(values, dtype=np.float64, count=len(values)) * scale
    p50, p99 = np.percentile(array, [50, 99])
    return {
        "n": int(array.size),
        "mean": float(array.mean()),
        "p50": float(p50),
        "p99": float(p99),
        "max": float(array.max()),
    }


def _mean(values: deque[float]) -> float | None:
    return float(sum(values) / len(values)) if values else None


class LearnerStats:
    """Counters since the learner's first start (restored from checkpoints) and recent windows.

    Not thread-safe by itself: the service guards it with one lock.
    """

    def __init__(self) -> None:
        self.started_at = time.time()
        self._started_mono = time.monotonic()
        self.received = 0
        self.applied = 0
        self.rejected: Counter[str] = Counter()
        self.missing = 0  # gradient frames that never arrived (actor_registry.py: seq gaps)
        self.weights_published = 0
        self.env_steps = 0
        self.episodes = 0
        self.lags: deque[float] = deque(maxlen=RECENT)
        self.own_lags: deque[float] = deque(maxlen=RECENT)
        self.latencies_s: deque[float] = deque(maxlen=RECENT)
        self.grad_norms: deque[float] = deque(maxlen=RECENT)
        self.clipped = 0
        self.returns: deque[float] = deque(maxlen=100)
        self.policy_loss: deque[float] = deque(maxlen=100)
        self.value_loss: deque[float] = deque(maxlen=100)
        self.entropy: deque[float] = deque(maxlen=100)
        self._rate_marks: deque[tuple[float, int]] = deque(maxlen=64)
        self.checkpoint: dict[str, Any] = {
            "path": None,
            "time": None,
            "version": None,
            "failures": 0,
            "last_error": None,
        }
        self.last_error: str | None = None
        self.last_update_at: float | None = None
        self.max_metric_abs = (
            math.inf
        )  # losses beyond it stay out of the means (the service sets it)

    # updates -------------------------------------------------------------------------------
    def reject(self, reason: str, detail: str | None = None) -> None:
        self.rejected[reason] += 1
        if detail:
            self.last_error = f"{reason}: {detail}"[:300]

    def checkpoint_failed(self, error: str) -> None:
        self.checkpoint["failures"] += 1
        self.checkpoint["last_error"] = error[:300]

    def record_updates(self, count: int, now: float) -> None:
        """``count`` updates a self-driven learner kind made from its own data."""
        if count:
            self.applied += count
            self.last_update_at = now

    def record_applied(
        self,
        packet: GradientPacket,
        lag: int,
        grad_norm: float,
        clipped: bool,
        now: float,
        own_lag: int = 0,
    ) -> None:
        self.applied += 1
        self.last_update_at = now
        self.env_steps += packet.env_steps
        self.episodes += packet.episodes
        self.lags.append(lag)
        self.own_lags.append(own_lag)
        self.grad_norms.append(grad_norm)
        self.clipped += clipped
        if packet.sent_at > 0:
            self.latencies_s.append(max(0.0, now - packet.sent_at))
        self.returns.extend(r for r in packet.episode_returns if math.isfinite(r))
        for window, value in (
            (self.policy_loss, packet.policy_loss),
            (self.value_loss, packet.value_loss),
            (self.entropy, packet.entropy),
        ):
            if math.isfinite(value) and abs(value) <= self.max_metric_abs:
                window.append(value)

    def mark_rate(self, updates: int) -> None:
        """Sample the update counter (called about twice a second) for ``updates_per_s``."""
        self._rate_marks.append((time.monotonic(), updates))

    def updates_per_s(self, updates: int, horizon_s: float = 10.0) -> float:
        now = time.monotonic()
        marks = [m for m in self._rate_marks if now - m[0] <= horizon_s]
        if not marks:
            return 0.0
        t0, u0 = marks[0]
        return (updates - u0) / (now - t0) if now - t0 > 1e-3 else 0.0

    # persistence ---------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        """The cumulative counters, as plain values for a checkpoint."""
        return {
            "received": self.received,
            "applied": self.applied,
            "rejected": dict(self.rejected),
            "missing": self.missing,
            "weights_published": self.weights_published,
            "env_steps": self.env_steps,
            "episodes": self.episodes,
            "clipped": self.clipped,
        }

    def restore(self, counters: dict[str, Any]) -> None:
        self.received = int(counters.get("received", 0))
        self.applied = int(counters.get("applied", 0))
        self.rejected = Counter({str(k): int(v) for k, v in counters.get("rejected", {}).items()})
        self.missing = int(counters.get("missing", 0))
        self.weights_published = int(counters.get("weights_published", 0))
        self.env_steps = int(counters.get("env_steps", 0))
        self.episodes = int(counters.get("episodes", 0))
        self.clipped = int(counters.get("clipped", 0))

    # the document --------------------------------------------------------------------------
    def document(
        self,
        *,
        version: int,
        max_staleness: int | None,
        queued: int,
        queue_size: int,
        actors: list[dict[str, Any]],
        config: dict[str, Any],
        extra: dict[str, Any] | None = None,
        max_own_lag: int | None = None,
    ) -> dict[str, Any]:
        staleness: dict[str, Any] = _summary(self.lags)
        staleness["limit"] = max_staleness
        staleness["own_lag"] = {**_summary(self.own_lags), "limit": max_own_lag}
        doc: dict[str, Any] = {
            "service": "learner",
            "version": version,
            "updates": self.applied,
            "updates_per_s": round(self.updates_per_s(self.applied), 3),
            "last_update_at": self.last_update_at,
            "gradients": {
                "received": self.received,
                "applied": self.applied,
                "rejected": dict(sorted(self.rejected.items())),
                "rejected_total": sum(self.rejected.values()),
                "missing": self.missing,
                "queued": queued,
                "queue_size": queue_size,
                "clipped": self.clipped,
                "last_error": self.last_error,
            },
            "staleness": staleness,
            "latency_ms": _summary(self.latencies_s, scale=1000.0),
            "grad_norm": _summary(self.grad_norms),
            "actors": actors,
            "actors_alive": sum(1 for a in actors if a["alive"]),
            "env_steps": self.env_steps,
            "episodes": self.episodes,
            "mean_episode_return": _mean(self.returns),
            "losses": {
                "policy": _mean(self.policy_loss),
                "value": _mean(self.value_loss),
                "entropy": _mean(self.entropy),
            },
            "weights_published": self.weights_published,
            "checkpoint": dict(self.checkpoint),
            "started_at": self.started_at,
            "uptime_s": round(time.monotonic() - self._started_mono, 3),
            "config": config,
        }
        doc.update(extra or {})
        return doc

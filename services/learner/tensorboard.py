"""The learner's TensorBoard scalars, taken from its status document every few seconds.

Scalars come from the status document (not from the learner's internals), so what TensorBoard
shows is exactly what ``seasnake status`` reports. The writer is created on first use, so a
learner without ``tensorboard_dir`` never imports TensorBoard.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

#: TensorBoard tag -> path into the status document
SCALARS: dict[str, tuple[str, ...]] = {
    "learner/updates_per_s": ("updates_per_s",),
    "learner/received": ("gradients", "received"),
    "learner/rejected": ("gradients", "rejected_total"),
    "learner/missing": ("gradients", "missing"),
    "learner/staleness_mean": ("staleness", "mean"),
    "learner/own_lag_mean": ("staleness", "own_lag", "mean"),
    "learner/latency_ms_p50": ("latency_ms", "p50"),
    "learner/latency_ms_p99": ("latency_ms", "p99"),
    "learner/grad_norm": ("grad_norm", "mean"),
    "learner/actors_alive": ("actors_alive",),
    "train/mean_episode_return": ("mean_episode_return",),
    "train/env_steps": ("env_steps",),
    "loss/policy": ("losses", "policy"),
    "loss/value": ("losses", "value"),
    "loss/entropy": ("losses", "entropy"),
    # kind ddpg (the replay learner): the mean Q of the last sampled batch is the seed's "mean Q"
    "ddpg/mean_q": ("learner", "losses", "q"),
    "ddpg/loss_critic": ("learner", "losses", "critic"),
    "ddpg/loss_actor": ("learner", "losses", "actor"),
    "ddpg/updates_per_s": ("learner", "updates_per_s"),
    "ddpg/table_inserted": ("learner", "inserted"),
    "ddpg/samples_per_insert": ("learner", "samples_per_insert"),
}


def _lookup(doc: dict[str, Any], path: tuple[str, ...]) -> Any:
    value: Any = doc
    for key in path:
        if not isinstance(value, dict):
            return None
        value = value.get(key)
    return value


class TensorBoardLog:
    """Writes :data:`SCALARS` of the status document at most every ``every_s`` seconds."""

    def __init__(self, directory: Path, every_s: float) -> None:
        self.directory = Path(directory)
        self.every_s = every_s
        self._writer: Any = None
        self._next = 0.0

    def maybe_log(self, now: float, status: Callable[[], dict[str, Any]]) -> bool:
        """Log the scalars of ``status()`` if a period has passed since the last time."""
        if now < self._next:
            return False
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(log_dir=str(self.directory))
        self._next = now + self.every_s
        doc = status()
        step = doc["version"]
        for tag, path in SCALARS.items():
            value = _lookup(doc, path)
            if isinstance(value, int | float):
                self._writer.add_scalar(tag, value, step)
        self._writer.flush()
        return True

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

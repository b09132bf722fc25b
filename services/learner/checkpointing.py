"""When the learner checkpoints, and how it resumes (the files themselves: ``common/checkpoints``).

A checkpoint is due every ``checkpoint_every_updates`` updates or ``checkpoint_every_s``
seconds, and at shutdown whenever something is new. Resuming takes the newest checkpoint that
loads; a file that does not is set aside as ``*.corrupt`` (so it is neither used nor kept in
place of a good one) and the next older one is tried. A checkpoint of another network is an
error (:class:`ModelMismatchError`), not a reason to start from scratch.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from seasnake.common.checkpoints import (
    CheckpointError,
    checkpoint_name,
    list_checkpoints,
    load_checkpoint,
    prune_checkpoints,
    save_checkpoint,
)
from seasnake.services.learner.kind import LearnerKind, ModelMismatchError

log = logging.getLogger("seasnake.learner.checkpoints")


class CheckpointPolicy:
    """Checkpoint cadence and the last checkpoint written or resumed from."""

    def __init__(self, every_updates: int, every_s: float, keep: int) -> None:
        self.every_updates = every_updates
        self.every_s = every_s
        self.keep = keep
        self.last_version: int | None = None
        self._last_mono = time.monotonic()

    def due(self, version: int, force: bool = False) -> bool:
        """Whether to write a checkpoint of ``version`` now (``force``: whenever it is new)."""
        if version == self.last_version:
            return False
        if force:
            return True
        since = version - (self.last_version or 0)
        elapsed = time.monotonic() - self._last_mono
        return bool(
            (self.every_updates and since >= self.every_updates)
            or (self.every_s and elapsed >= self.every_s)
        )

    def due_by_count(self, version: int) -> bool:
        """Whether the update count alone makes a checkpoint due (checked after each update)."""
        return bool(self.every_updates and version - (self.last_version or 0) >= self.every_updates)

    def save(self, directory: Path, kind: LearnerKind, counters: dict[str, Any]) -> Path:
        """Write ``kind``'s state with ``counters`` into ``directory``; keep the newest ``keep``.
        Raises ``OSError`` when the directory is unusable (then the next try waits a period)."""
        version = kind.version
        try:
            state = kind.state()
            path = Path(directory) / checkpoint_name(version)
            save_checkpoint(
                path,
                model=state.model,
                optimizer=state.optimizer_state,
                version=version,
                counters={**counters, **state.counters},
            )
            prune_checkpoints(directory, self.keep)
        except OSError:
            self._last_mono = time.monotonic()
            raise
        self.last_version = version
        self._last_mono = time.monotonic()
        log.info("checkpoint %s", path)
        return path

    def resume(
        self, directory: Path, new_kind: Callable[[], LearnerKind]
    ) -> tuple[LearnerKind, dict[str, Any], Path] | None:
        """The newest loadable checkpoint in ``directory`` restored into ``new_kind()``, with
        its payload and path; ``None`` when there is none."""
        for path in reversed(list_checkpoints(directory)):
            try:
                payload = load_checkpoint(path)
                kind = new_kind()
                kind.restore(payload)
            except ModelMismatchError as exc:
                raise ModelMismatchError(f"{path}: {exc}") from None
            except (CheckpointError, ValueError, RuntimeError, KeyError, TypeError) as exc:
                quarantine(path, str(exc).splitlines()[0])
                continue
            self.last_version = kind.version
            log.info("resumed from %s at version %d", path, kind.version)
            return kind, payload, path
        return None


def quarantine(path: Path, reason: str) -> None:
    """Set an unloadable checkpoint aside as ``*.corrupt``."""
    target = path.with_name(path.name + ".corrupt")
    try:
        path.replace(target)
    except OSError as exc:
        log.warning("unloadable checkpoint %s (%s); cannot move it aside: %s", path, reason, exc)
        return
    log.warning("unloadable checkpoint set aside as %s: %s", target, reason)

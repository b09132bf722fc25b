"""What one identity may put into replay (issue 25): tables it may create, bytes it may store,
and the magnitude of the numbers it sends.

- **tables**: an identity may create at most ``tables_per_identity`` transition tables (its
  env ids), and with ``env_ids`` set only tables of those ids; more is ``over_quota`` /
  ``unknown_env``;
- **bytes**: the transitions an identity stored (this run's inserts plus what recovery read
  back of its own) may total at most ``identity_bytes`` (array bytes). Segment files are the
  record and stay on disk, so this bounds both the identity's part of the memory and of the
  disk, and with them the time recovery takes; past it inserts are ``over_quota``;
- **magnitude**: every float of an insert (observations, actions, rewards, in bounded and
  unbounded dimensions alike) must be within ``max_value_abs``, else ``out_of_bounds``.
"""

from __future__ import annotations

import threading
from collections import Counter
from typing import Any

import numpy as np

from seasnake.common.codec import FrameError
from seasnake.services.replay.records import TransitionBlock


def block_bytes(block: TransitionBlock) -> int:
    return sum(int(a.nbytes) for a in block.arrays.values())


def check_magnitude(block: TransitionBlock, limit: float) -> None:
    """``FrameError("out_of_bounds")`` when a float of ``block`` is beyond ``limit``."""
    for name, values in block.arrays.items():
        if values.dtype.kind == "f" and values.size:
            peak = float(np.max(np.abs(values)))
            if not peak <= limit:
                raise FrameError(
                    "out_of_bounds",
                    f"{name}: magnitude {peak:.3g} beyond max_value_abs {limit:.3g}",
                )


class IdentityBytes:
    """Bytes stored per identity, against one budget (0 = unbounded). Thread-safe."""

    def __init__(self, budget: int) -> None:
        self.budget = budget
        self._used: Counter[str] = Counter()
        self._lock = threading.Lock()
        self.refused = 0

    def reserve(self, block: TransitionBlock) -> None:
        """Count ``block`` against its sender, or raise ``FrameError("over_quota")``."""
        size = block_bytes(block)
        with self._lock:
            used = self._used[block.actor_id]
            if self.budget and used + size > self.budget:
                self.refused += 1
                raise FrameError(
                    "over_quota",
                    f"{block.actor_id} stored {used} bytes; {size} more exceed identity_bytes "
                    f"{self.budget}",
                )
            self._used[block.actor_id] = used + size

    def add(self, block: TransitionBlock) -> None:
        """Count a block without checking (recovered data)."""
        with self._lock:
            self._used[block.actor_id] += block_bytes(block)

    def release(self, block: TransitionBlock) -> None:
        with self._lock:
            self._used[block.actor_id] -= block_bytes(block)

    def status(self, top: int = 16) -> dict[str, Any]:
        with self._lock:
            return {
                "budget": self.budget,
                "refused": self.refused,
                "bytes": dict(self._used.most_common(top)),
            }

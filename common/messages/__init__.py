"""Pydantic headers of every bus message, one module per conversation (see docs/protocol.md)."""

import time


def sequence_start() -> int:
    """First sequence number of a process's frames: microseconds since the epoch.

    Receivers deduplicate by ``(actor_id, seq)`` (also across their own restarts), so a sender
    restarted under the same id must continue above its previous numbers, not from 0.
    """
    return time.time_ns() // 1000

"""What an acceptable transition batch is: every check an insert passes before it is stored.

A rejected batch gets a short reason label (the codec's ``FrameError`` reasons: ``bad_frame``,
``too_large``, ``unknown_version``, ``bad_header``, ``wrong_type``, ``bad_array``,
``bad_dtype``, ``bad_shape``, ``non_finite``), which the server counts and returns in the
``InsertAck``. Nothing invalid reaches the files.
"""

from __future__ import annotations

import numpy as np

from seasnake.common.codec import FrameError, decode, require
from seasnake.common.messages.replay import TransitionBatch
from seasnake.services.replay.records import ARRAY_NAMES, TransitionBlock


def validate_batch(
    frame: bytes, *, max_bytes: int, max_batch: int, max_obs_elements: int
) -> TransitionBlock:
    """Decode and check a ``TransitionBatch`` frame; raise ``FrameError`` with a reason."""
    header, arrays = decode(frame, TransitionBatch, max_bytes=max_bytes)
    extra = sorted(set(arrays) - set(ARRAY_NAMES))
    if extra:
        raise FrameError("bad_array", f"unknown arrays {extra}")
    obs = require(arrays, "obs", dtype="<f4", finite=True)
    if obs.ndim < 1 or obs.shape[0] == 0:
        raise FrameError("bad_shape", f"obs: shape {obs.shape}, expected (B>=1, *obs)")
    batch = obs.shape[0]
    if batch > max_batch:
        raise FrameError("too_large", f"batch of {batch} exceeds {max_batch} transitions")
    if int(np.prod(obs.shape[1:], dtype=np.int64)) > max_obs_elements:
        raise FrameError("too_large", f"observation of shape {obs.shape[1:]} is too large")
    require(arrays, "next_obs", dtype="<f4", shape=tuple(obs.shape), finite=True)
    action = require(arrays, "action")
    if action.dtype.str not in ("<i8", "<f4"):
        raise FrameError("bad_dtype", f"action: dtype {action.dtype.str}, expected <i8 or <f4")
    if action.ndim < 1 or action.shape[0] != batch:
        raise FrameError("bad_shape", f"action: shape {action.shape}, expected ({batch}, ...)")
    if int(np.prod(action.shape[1:], dtype=np.int64)) > max_obs_elements:
        raise FrameError("too_large", f"action of shape {action.shape[1:]} is too large")
    if action.dtype.kind == "f" and not np.isfinite(action).all():
        raise FrameError("non_finite", "action: contains NaN or infinity")
    require(arrays, "reward", dtype="<f4", shape=(batch,), finite=True)
    require(arrays, "terminated", dtype="|b1", shape=(batch,))
    require(arrays, "truncated", dtype="|b1", shape=(batch,))
    return TransitionBlock(
        actor_id=header.actor_id,
        actor_kind=header.actor_kind,
        env_id=header.env_id,
        seq=header.seq,
        arrays={name: np.array(arrays[name]) for name in ARRAY_NAMES},
    )

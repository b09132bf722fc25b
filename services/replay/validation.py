"""What an acceptable transition batch is: every check an insert passes before it is stored.

The checks are those of the transition schema
(:data:`~seasnake.common.messages.transition.TRANSITION`), field by field: every field present
and no other, of one of its dtypes, B (the batch size, 1 to ``max_batch``) first; a field of a
space at most ``max_obs_elements`` numbers per transition and of the same shape as the space's
other fields (``next_obs`` as ``obs``); any other field one number per transition; floats
finite. The table's signature (:mod:`~seasnake.services.replay.signature`) then checks the
environment's shapes and bounds.

A rejected batch gets a short reason label (the codec's ``FrameError`` reasons: ``bad_frame``,
``too_large``, ``unknown_version``, ``bad_header``, ``wrong_type``, ``bad_array``,
``bad_dtype``, ``bad_shape``, ``non_finite``), which the server counts and returns in the
``InsertAck``. Nothing invalid reaches the files.
"""

from __future__ import annotations

import numpy as np

from seasnake.common.codec import FrameError, decode, require
from seasnake.common.messages.replay import TransitionBatch
from seasnake.common.messages.transition import TRANSITION, TransitionSchema
from seasnake.services.replay.records import TransitionBlock


def validate_batch(
    frame: bytes,
    *,
    max_bytes: int,
    max_batch: int,
    max_obs_elements: int,
    schema: TransitionSchema = TRANSITION,
) -> TransitionBlock:
    """Decode and check a ``TransitionBatch`` frame; raise ``FrameError`` with a reason."""
    header, arrays = decode(frame, TransitionBatch, max_bytes=max_bytes)
    extra = sorted(set(arrays) - set(schema.names))
    if extra:
        raise FrameError("bad_array", f"unknown arrays {extra}")
    batch = -1
    space_shapes: dict[str, tuple[int, ...]] = {}  # per space: the shape its first field has
    for field in schema.fields:
        name = field.name
        values = require(arrays, name)
        if values.dtype.str not in field.dtypes:
            raise FrameError(
                "bad_dtype",
                f"{name}: dtype {values.dtype.str}, expected {' or '.join(field.dtypes)}",
            )
        if batch < 0:  # the first field gives the batch size
            if values.ndim < 1 or values.shape[0] == 0:
                raise FrameError("bad_shape", f"{name}: shape {values.shape}, expected (B>=1, ...)")
            batch = values.shape[0]
            if batch > max_batch:
                raise FrameError("too_large", f"batch of {batch} exceeds {max_batch} transitions")
        if field.space is None:
            if values.shape != (batch,):
                raise FrameError("bad_shape", f"{name}: shape {values.shape}, expected ({batch},)")
        else:
            if values.ndim < 1 or values.shape[0] != batch:
                raise FrameError(
                    "bad_shape", f"{name}: shape {values.shape}, expected ({batch}, ...)"
                )
            item = tuple(values.shape[1:])
            if int(np.prod(item, dtype=np.int64)) > max_obs_elements:
                raise FrameError("too_large", f"{name} of shape {item} is too large")
            first = space_shapes.setdefault(field.space, item)
            if item != first:
                raise FrameError(
                    "bad_shape",
                    f"{name}: shape {values.shape}, expected {(batch, *first)} (its space's)",
                )
        if values.dtype.kind == "f" and not np.isfinite(values).all():
            raise FrameError("non_finite", f"{name}: contains NaN or infinity")
    return TransitionBlock(
        actor_id=header.actor_id,
        actor_kind=header.actor_kind,
        env_id=header.env_id,
        seq=header.seq,
        arrays={name: np.array(arrays[name]) for name in schema.names},
    )

"""A table's signature: the dtype and shape of every field of an item, and finite bounds where the
environment's spaces declare them (Reverb's ``Table(signature=...)``).

Every insert is checked against its table's signature before anything is written; a mismatch is a
:class:`~seasnake.common.codec.FrameError` whose reason (``bad_dtype``, ``bad_shape``,
``non_finite``, ``out_of_bounds``) the server counts, per table and in total.

A transition table's signature is the transition schema
(:data:`~seasnake.common.messages.transition.TRANSITION`) applied to the environment's spaces
(:meth:`Signature.from_spaces`, any gymnasium ``Box``, ``Discrete`` or ``MultiDiscrete`` space):
a field of a space gets that space's shape and finite bounds (observations travel as ``float32``,
actions as ``int64`` within ``[start, start + n - 1]`` for discrete spaces or ``float32`` within a
``Box``'s bounds), any other field is one number of its declared dtype. A table for an
environment the server cannot build takes the dtypes and shapes of its first accepted batch
(:meth:`Signature.from_arrays`, no bounds).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from seasnake.common.codec import FrameError
from seasnake.common.messages.transition import TRANSITION, TransitionSchema


@dataclass(frozen=True)
class FieldSpec:
    """One field of an item: dtype (numpy ``str`` form, e.g. ``<f4``), shape of one item, and
    optional element-wise bounds (``None``: unbounded; infinite entries are not checked)."""

    dtype: str
    shape: tuple[int, ...]
    low: np.ndarray | None = None
    high: np.ndarray | None = None

    @property
    def item_bytes(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) * np.dtype(self.dtype).itemsize

    def check(self, name: str, values: np.ndarray, batch: int) -> None:
        """Raise ``FrameError`` unless ``values`` is ``batch`` items of this field."""
        if values.dtype.str != self.dtype:
            raise FrameError(
                "bad_dtype", f"{name}: dtype {values.dtype.str}, expected {self.dtype}"
            )
        if values.shape != (batch, *self.shape):
            raise FrameError(
                "bad_shape", f"{name}: shape {values.shape}, expected {(batch, *self.shape)}"
            )
        if values.dtype.kind == "f" and not np.isfinite(values).all():
            raise FrameError("non_finite", f"{name}: contains NaN or infinity")
        for bound, outside, word in (
            (self.low, np.less, "below"),
            (self.high, np.greater, "above"),
        ):
            if bound is not None:
                bad = outside(values, bound)
                if bad.any():
                    where = tuple(int(i) for i in np.argwhere(bad)[0])
                    raise FrameError(
                        "out_of_bounds",
                        f"{name}{list(where)} = {values[where]!r} is {word} the space's bound"
                        f" {bound[where[1:]]!r}",
                    )

    def describe(self) -> dict[str, Any]:
        """JSON form (status, docs): bounds as lists with ``null`` for an unbounded element."""
        out: dict[str, Any] = {"dtype": self.dtype, "shape": list(self.shape)}
        for key, bound in (("low", self.low), ("high", self.high)):
            if bound is not None:
                out[key] = [None if not np.isfinite(v) else v.item() for v in bound.ravel()]
        return out


def _bounds(low: Any, high: Any, shape: tuple[int, ...], dtype: str) -> tuple[Any, Any]:
    """The finite part of a space's bounds (``None`` when no element is bounded)."""
    low = np.broadcast_to(np.asarray(low, dtype=np.float64), shape)
    high = np.broadcast_to(np.asarray(high, dtype=np.float64), shape)
    found = []
    for bound, fill in ((low, -np.inf), (high, np.inf)):
        finite = np.isfinite(bound)
        found.append(np.where(finite, bound, fill).astype(dtype) if finite.any() else None)
    return found[0], found[1]


def space_field(space: Any) -> FieldSpec:
    """The field of one observation or action of a gymnasium ``space``."""
    from gymnasium import spaces

    if isinstance(space, spaces.Box):
        shape = tuple(int(n) for n in space.shape)
        low, high = _bounds(space.low, space.high, shape, "<f4")
        return FieldSpec("<f4", shape, low, high)
    if isinstance(space, spaces.Discrete):
        start = int(space.start)
        return FieldSpec(
            "<i8", (), np.array(start, "<i8"), np.array(start + int(space.n) - 1, "<i8")
        )
    if isinstance(space, spaces.MultiDiscrete):
        shape = tuple(int(n) for n in space.shape)
        start = np.asarray(space.start, dtype="<i8")
        return FieldSpec("<i8", shape, start, start + np.asarray(space.nvec, dtype="<i8") - 1)
    if isinstance(space, spaces.MultiBinary):
        shape = tuple(int(n) for n in np.atleast_1d(space.n))
        return FieldSpec("<i8", shape, np.zeros(shape, "<i8"), np.ones(shape, "<i8"))
    raise ValueError(f"no table signature for a {type(space).__name__} space (Box, Discrete, ...)")


@dataclass(frozen=True)
class Signature:
    """The fields of a table's items, checked on every insert."""

    fields: Mapping[str, FieldSpec]
    source: str = "declared"  # "env" (from the spaces), "first_batch", "declared"

    @classmethod
    def from_spaces(
        cls, observation_space: Any, action_space: Any, schema: TransitionSchema = TRANSITION
    ) -> Signature:
        """The signature of ``schema``'s transitions for any gymnasium observation and action
        space."""
        of_space = {
            "observation": space_field(observation_space),
            "action": space_field(action_space),
        }
        fields = {}
        for field in schema.fields:
            if field.space is None:
                fields[field.name] = FieldSpec(field.dtypes[0], ())
                continue
            spec = of_space[field.space]
            if spec.dtype not in field.dtypes:  # e.g. discrete observations travel as float32
                dtype = field.dtypes[0]
                bounds = (None if b is None else b.astype(dtype) for b in (spec.low, spec.high))
                spec = FieldSpec(dtype, spec.shape, *bounds)
            fields[field.name] = spec
        return cls(fields, source="env")

    @classmethod
    def from_env(cls, env_id: str) -> Signature:
        """Build ``env_id`` once (gymnasium) and read its spaces; ``ValueError`` if it cannot."""
        import gymnasium  # the seasnake/* ids are registered by importing seasnake

        try:
            env = gymnasium.make(env_id)
        except Exception as exc:  # an unregistered id, or an env that fails to build
            raise ValueError(f"cannot build environment {env_id!r}: {exc}") from None
        try:
            return cls.from_spaces(env.observation_space, env.action_space)
        finally:
            env.close()

    @classmethod
    def from_arrays(
        cls, arrays: Mapping[str, np.ndarray], schema: TransitionSchema = TRANSITION
    ) -> Signature:
        """The dtypes and shapes of a (validated) batch of ``schema``'s fields, without bounds."""
        fields = {
            name: FieldSpec(arrays[name].dtype.str, tuple(arrays[name].shape[1:]))
            for name in schema.names
        }
        return cls(fields, source="first_batch")

    @property
    def item_bytes(self) -> int:
        """Bytes of one item (all fields)."""
        return sum(spec.item_bytes for spec in self.fields.values())

    def check(self, arrays: Mapping[str, np.ndarray]) -> int:
        """Raise ``FrameError`` unless ``arrays`` are a batch of items; return the batch size."""
        extra = sorted(set(arrays) - set(self.fields))
        missing = sorted(set(self.fields) - set(arrays))
        if extra or missing:
            raise FrameError("bad_array", f"arrays {sorted(arrays)}: expected {list(self.fields)}")
        first = next(iter(self.fields))
        batch = int(arrays[first].shape[0]) if arrays[first].ndim else 0
        if batch == 0:
            raise FrameError("bad_shape", f"{first}: an empty batch")
        for name, spec in self.fields.items():
            spec.check(name, arrays[name], batch)
        return batch

    def describe(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "fields": {name: spec.describe() for name, spec in self.fields.items()},
        }

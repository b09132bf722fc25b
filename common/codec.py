"""Binary frames for the bus: a small versioned JSON header and raw little-endian arrays.

Layout of a frame::

    b"SSNK" | u8 codec version | u32 header length (LE) | header JSON (utf-8) | array bytes...

The header is an :class:`Envelope`: the message type and its schema version, the message's own
fields (validated by the message's pydantic model) and a table of the arrays that follow (name,
dtype, shape). Only plain numeric little-endian dtypes are allowed, so decoding never executes
anything (no pickle) and a frame is either fully valid or rejected with a :class:`FrameError`
whose ``reason`` is a short counter label.

Every decoder is bounded before it allocates or recurses: the frame's size (``max_bytes``), the
header's size (:data:`MAX_HEADER_BYTES`), its JSON nesting depth (:data:`MAX_JSON_DEPTH`, checked
by a flat scan before ``json.loads``, so a header of 100,000 brackets is a ``bad_header`` and not
a ``RecursionError``), the number of arrays (:data:`MAX_ARRAYS`) and their dimensions and bytes
(:data:`MAX_NDIM`, never past the frame's end). :func:`load_json` is the same bounded JSON parser
for other bus payloads and stored records.
"""

from __future__ import annotations

import json
import math
import re
import struct
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

import numpy as np
from pydantic import BaseModel, Field, ValidationError

MAGIC = b"SSNK"
CODEC_VERSION = 1
DEFAULT_MAX_BYTES = 64 * 1024 * 1024
_PREFIX = struct.Struct("<4sBI")
#: More dimensions than any bus array needs (numpy itself stops at 64).
MAX_NDIM = 32
#: The largest JSON header: bus headers are a few hundred bytes to a few KB (a gradient packet
#: with 10,000 episode returns, the longest list any message allows, is about 200 KB).
MAX_HEADER_BYTES = 1024 * 1024
#: Deeper than any message (an envelope is 4 levels deep) and far below Python's recursion limit.
MAX_JSON_DEPTH = 32
#: More arrays than any message carries (a transition batch has 6).
MAX_ARRAYS = 64
# Every ``FrameError.reason`` the codec gives (receivers count rejections under these labels).
FRAME_REASONS = (
    "bad_frame",
    "too_large",
    "unknown_version",
    "bad_header",
    "wrong_type",
    "bad_array",
    "bad_dtype",
    "bad_shape",
    "non_finite",
    "too_deep",
)
ALLOWED_DTYPES = frozenset({"<f4", "<f8", "<i4", "<i8", "<u4", "<u8", "|u1", "|i1", "|b1"})


class FrameError(ValueError):
    """A frame that cannot be accepted. ``reason`` is a stable label for rejection counters."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class ArraySpec(BaseModel):
    name: str = Field(min_length=1, max_length=64)
    dtype: str
    shape: list[int]


class Envelope(BaseModel):
    type: str
    version: int
    fields: dict[str, Any] = Field(default_factory=dict)
    arrays: list[ArraySpec] = Field(default_factory=list)


class Message(BaseModel):
    """Base of every bus message header. Subclasses set ``frame_type`` and ``frame_version``.

    ``frame_versions`` lists the schema versions a reader accepts (default: only the current).
    """

    frame_type: ClassVar[str] = ""
    frame_version: ClassVar[int] = 1
    frame_versions: ClassVar[tuple[int, ...]] = ()


M = TypeVar("M", bound=Message)


_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')
_OPEN = np.zeros(256, dtype=np.int8)
_OPEN[[ord("["), ord("{")]] = 1
_OPEN[[ord("]"), ord("}")]] = -1


def json_depth(data: bytes) -> int:
    """The deepest bracket nesting of JSON text, by a flat scan (strings skipped, no recursion).

    Linear in ``len(data)``; for malformed text the figure is an upper bound of what a parser
    would reach, which is what a limit needs.
    """
    bare = _STRING.sub(b"", bytes(data))
    if not bare:
        return 0
    steps = _OPEN[np.frombuffer(bare, dtype=np.uint8)]
    return int(np.cumsum(steps, dtype=np.int64).max(initial=0))


def _no_constants(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def load_json(
    data: bytes | bytearray | memoryview | str,
    *,
    max_bytes: int = MAX_HEADER_BYTES,
    max_depth: int = MAX_JSON_DEPTH,
) -> Any:
    """Parse untrusted JSON within bounds; raise :class:`FrameError` (never anything else).

    Reasons: ``too_large`` (more than ``max_bytes``), ``too_deep`` (nesting past ``max_depth``),
    ``bad_header`` (not UTF-8 JSON; ``NaN``/``Infinity`` tokens and integers of more than 4,300
    digits included).
    """
    raw = data.encode() if isinstance(data, str) else bytes(data)
    if len(raw) > max_bytes:
        raise FrameError("too_large", f"JSON of {len(raw)} bytes exceeds {max_bytes}")
    depth = json_depth(raw)
    if depth > max_depth:
        raise FrameError("too_deep", f"JSON nested {depth} deep, the limit is {max_depth}")
    try:
        return json.loads(raw, parse_constant=_no_constants)
    except (ValueError, RecursionError) as exc:  # RecursionError: belt and braces
        raise FrameError("bad_header", str(exc).splitlines()[0][:200]) from None


def _canonical(array: np.ndarray) -> np.ndarray:
    array = np.asarray(array)
    if array.dtype.kind == "b":
        return np.ascontiguousarray(array, dtype="|b1")
    little = array.dtype.newbyteorder("<") if array.dtype.byteorder == ">" else array.dtype
    return np.ascontiguousarray(array, dtype=little)


def encode(message: Message, arrays: Mapping[str, np.ndarray] | None = None) -> bytes:
    """Serialize a message header and its arrays into one frame."""
    specs: list[ArraySpec] = []
    blobs: list[bytes] = []
    for name, value in (arrays or {}).items():
        array = _canonical(value)
        dtype = array.dtype.str
        if dtype not in ALLOWED_DTYPES:
            raise TypeError(f"array {name!r}: dtype {dtype} is not allowed on the bus")
        specs.append(ArraySpec(name=name, dtype=dtype, shape=list(array.shape)))
        blobs.append(array.tobytes())
    envelope = Envelope(
        type=type(message).frame_type,
        version=type(message).frame_version,
        fields=message.model_dump(mode="json"),
        arrays=specs,
    )
    header = envelope.model_dump_json().encode()
    return b"".join([_PREFIX.pack(MAGIC, CODEC_VERSION, len(header)), header, *blobs])


def peek_type(frame: bytes) -> str:
    """The message type of a frame without validating its fields (for dispatch)."""
    return _envelope(frame, DEFAULT_MAX_BYTES)[0].type


def _envelope(frame: bytes, max_bytes: int) -> tuple[Envelope, int]:
    if not isinstance(frame, bytes | bytearray | memoryview):
        raise FrameError("bad_frame", "payload is not bytes")
    if len(frame) > max_bytes:
        raise FrameError("too_large", f"{len(frame)} bytes exceeds the limit of {max_bytes}")
    if len(frame) < _PREFIX.size:
        raise FrameError("bad_frame", f"{len(frame)} bytes is shorter than a frame prefix")
    magic, codec_version, header_len = _PREFIX.unpack_from(frame)
    if magic != MAGIC:
        raise FrameError("bad_frame", "missing SSNK magic")
    if codec_version != CODEC_VERSION:
        raise FrameError("unknown_version", f"codec version {codec_version}")
    if header_len > MAX_HEADER_BYTES:
        raise FrameError("too_large", f"header of {header_len} bytes exceeds {MAX_HEADER_BYTES}")
    end = _PREFIX.size + header_len
    if end > len(frame):
        raise FrameError("bad_frame", "header runs past the end of the frame")
    parsed = load_json(frame[_PREFIX.size : end])
    try:
        envelope = Envelope.model_validate(parsed)
    except (ValueError, ValidationError) as exc:
        raise FrameError("bad_header", str(exc).splitlines()[0]) from None
    if len(envelope.arrays) > MAX_ARRAYS:
        raise FrameError("bad_array", f"{len(envelope.arrays)} arrays, the limit is {MAX_ARRAYS}")
    return envelope, end


def decode(
    frame: bytes, message_type: type[M], *, max_bytes: int = DEFAULT_MAX_BYTES
) -> tuple[M, dict[str, np.ndarray]]:
    """Validate and decode a frame of ``message_type``; raise :class:`FrameError` otherwise.

    The returned arrays are read-only views into ``frame``; copy them to keep or modify them.
    """
    envelope, offset = _envelope(frame, max_bytes)
    if envelope.type != message_type.frame_type:
        raise FrameError(
            "wrong_type", f"got {envelope.type!r}, expected {message_type.frame_type!r}"
        )
    accepted = message_type.frame_versions or (message_type.frame_version,)
    if envelope.version not in accepted:
        raise FrameError("unknown_version", f"{envelope.type} schema version {envelope.version}")
    arrays: dict[str, np.ndarray] = {}
    view = memoryview(frame)
    for spec in envelope.arrays:
        if spec.dtype not in ALLOWED_DTYPES:
            raise FrameError("bad_array", f"{spec.name}: dtype {spec.dtype!r} not allowed")
        if (
            len(spec.shape) > MAX_NDIM
            or any(not 0 <= dim <= len(frame) for dim in spec.shape)
            or spec.name in arrays
        ):
            raise FrameError("bad_array", f"{spec.name}: bad shape or duplicate name")
        dtype = np.dtype(spec.dtype)
        # Python ints: a hostile shape such as (2**32, 2**32) must not wrap around in int64;
        # no real dimension exceeds the frame's length (numpy refuses even empty giant arrays)
        nbytes = math.prod(spec.shape) * dtype.itemsize
        if offset + nbytes > len(frame):
            raise FrameError("bad_array", f"{spec.name}: data runs past the end of the frame")
        arrays[spec.name] = np.frombuffer(view[offset : offset + nbytes], dtype=dtype).reshape(
            spec.shape
        )
        offset += nbytes
    if offset != len(frame):
        raise FrameError("bad_frame", f"{len(frame) - offset} trailing bytes")
    try:
        message = message_type.model_validate(envelope.fields)
    except (ValidationError, ValueError, TypeError, RecursionError) as exc:
        raise FrameError("bad_header", str(exc).splitlines()[0][:200]) from None
    return message, arrays


def require(
    arrays: Mapping[str, np.ndarray],
    name: str,
    *,
    dtype: str | None = None,
    shape: tuple[int | None, ...] | None = None,
    finite: bool = False,
) -> np.ndarray:
    """Fetch a named array, checking dtype, shape (None = any size) and finiteness."""
    if name not in arrays:
        raise FrameError("bad_array", f"missing array {name!r}")
    array = arrays[name]
    if dtype is not None and array.dtype.str != np.dtype(dtype).str:
        raise FrameError("bad_dtype", f"{name}: dtype {array.dtype.str}, expected {dtype}")
    if shape is not None and (
        array.ndim != len(shape)
        or any(
            want is not None and want != got for want, got in zip(shape, array.shape, strict=True)
        )
    ):
        raise FrameError("bad_shape", f"{name}: shape {array.shape}, expected {shape}")
    if finite and array.dtype.kind == "f" and not np.isfinite(array).all():
        raise FrameError("non_finite", f"{name}: contains NaN or infinity")
    return array

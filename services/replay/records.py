"""The on-disk record of one online transition batch: a JSON message with a published schema.

Every insert becomes one MCAP message on the ``/replay/transitions`` channel, encoded as JSON
(``message_encoding="json"``) under the JSON Schema :data:`TRANSITIONS_SCHEMA`, so the ``mcap``
tools and Foxglove open a segment without any seasnake code. Arrays are stored compactly as
base64 of their raw little-endian bytes with their dtype and shape beside them (JSON numbers
would be ~4x larger and ~20x slower to write)::

    {"actor_id": "a1", "actor_kind": "env", "env_id": "seasnake/SnakeWindows-v0", "seq": 7,
     "count": 256,
     "arrays": {"obs": {"dtype": "<f4", "shape": [256, 7], "base64": "..."}, ...}}

The arrays are the fields of the transition schema
(:data:`~seasnake.common.messages.transition.TRANSITION`); the JSON Schema is derived from it.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from seasnake.common.codec import ALLOWED_DTYPES
from seasnake.common.messages.transition import TRANSITION, TransitionSchema

TOPIC = "/replay/transitions"
SCHEMA_NAME = "seasnake.replay.TransitionBatch"
RECORD_VERSION = 1


def transitions_json_schema(schema: TransitionSchema = TRANSITION) -> dict[str, Any]:
    """The JSON Schema of a stored record of ``schema``'s transitions."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": SCHEMA_NAME,
        "description": "A batch of online transitions from one actor (seasnake replay segment).",
        "type": "object",
        "required": ["version", "actor_id", "actor_kind", "env_id", "seq", "count", "arrays"],
        "properties": {
            "version": {"type": "integer", "const": RECORD_VERSION},
            "actor_id": {"type": "string", "minLength": 1},
            "actor_kind": {"type": "string"},
            "env_id": {"type": "string"},
            "seq": {"type": "integer", "minimum": 0},
            "count": {"type": "integer", "minimum": 1},
            "arrays": {
                "type": "object",
                "required": list(schema.names),
                "additionalProperties": False,
                "properties": {
                    name: {
                        "type": "object",
                        "required": ["dtype", "shape", "base64"],
                        "properties": {
                            "dtype": {"enum": sorted(ALLOWED_DTYPES)},
                            "shape": {
                                "type": "array",
                                "items": {"type": "integer", "minimum": 0},
                            },
                            "base64": {
                                "type": "string",
                                "contentEncoding": "base64",
                                "description": "raw little-endian array bytes, C order",
                            },
                        },
                    }
                    for name in schema.names
                },
            },
        },
    }


TRANSITIONS_SCHEMA = transitions_json_schema()
SCHEMA_BYTES = json.dumps(TRANSITIONS_SCHEMA).encode()


class RecordError(ValueError):
    """A stored record that does not decode (a corrupt or foreign segment)."""


@dataclass
class TransitionBlock:
    """One validated batch of transitions: who sent it and its arrays (first dimension B)."""

    actor_id: str
    actor_kind: str
    env_id: str
    seq: int
    arrays: dict[str, np.ndarray] = field(repr=False)

    @property
    def count(self) -> int:
        return int(next(iter(self.arrays.values())).shape[0])

    @property
    def key(self) -> tuple[str, int]:
        """The idempotency key of the insert."""
        return self.actor_id, self.seq


def encode_record(block: TransitionBlock, schema: TransitionSchema = TRANSITION) -> bytes:
    """The JSON message bytes of ``block`` (JSON Schema :func:`transitions_json_schema`)."""
    arrays = {
        name: {
            "dtype": block.arrays[name].dtype.str,
            "shape": list(block.arrays[name].shape),
            "base64": base64.b64encode(np.ascontiguousarray(block.arrays[name])).decode(),
        }
        for name in schema.names
    }
    record = {
        "version": RECORD_VERSION,
        "actor_id": block.actor_id,
        "actor_kind": block.actor_kind,
        "env_id": block.env_id,
        "seq": block.seq,
        "count": block.count,
        "arrays": arrays,
    }
    return json.dumps(record, separators=(",", ":")).encode()


def decode_record(data: bytes, schema: TransitionSchema = TRANSITION) -> TransitionBlock:
    """Parse a stored record; raise :class:`RecordError` with the reason if it is not one."""
    try:
        record = json.loads(data)
        if record["version"] != RECORD_VERSION:
            raise RecordError(f"record version {record['version']!r}")
        arrays: dict[str, np.ndarray] = {}
        for name in schema.names:
            spec = record["arrays"][name]
            if spec["dtype"] not in ALLOWED_DTYPES:
                raise RecordError(f"{name}: dtype {spec['dtype']!r}")
            raw = base64.b64decode(spec["base64"])
            arrays[name] = np.frombuffer(raw, dtype=np.dtype(spec["dtype"])).reshape(spec["shape"])
        block = TransitionBlock(
            actor_id=str(record["actor_id"]),
            actor_kind=str(record["actor_kind"]),
            env_id=str(record["env_id"]),
            seq=int(record["seq"]),
            arrays=arrays,
        )
    except RecordError:
        raise
    except (ValueError, KeyError, TypeError) as exc:
        raise RecordError(f"undecodable transition record: {exc}") from None
    if any(array.shape[:1] != (block.count,) for array in arrays.values()):
        raise RecordError("arrays disagree on the batch size")
    return block

"""The project's one format for robot trials: an MCAP file of JSON messages with JSON Schemas.

Hardware imports, simulated trials and the replay server all read and write this. JSON with
``jsonschema`` channel schemas opens in Foxglove without plugins, and float64 values round-trip
exactly (Python writes the shortest repr that parses back to the same double). Chunks are
zstd-compressed.

Layout (header profile ``seasnake.trials``; every message carries its trial's index ``trial``
within the file, and a file holds its trials one after the other):

``/trial`` (schema ``seasnake.Trial``), one message per trial, before its steps::

    {"format_version": 1, "trial": 0, "name": "forward-50443", "source": "hardware",
     "controller": "compliant", "params": {ShapeParams fields}, "original_file": "...",
     "reproduction_error": 2.6e-14 | null, "verified": true, "seed": null, "extra": {},
     "steps": 934, "initial_shape": [2W floats], "has_logged_actions": false}

``/step`` (schema ``seasnake.TrialStep``), one message per control step k = 0..steps-1::

    {"trial": 0, "step": k, "tau_ext": [N], "shape_force": [2W], "angles": [N],
     "phase": theta after step k, "position": [3] | null (motion-capture dropout),
     "desired_shape": [2W] (x after step k, shift included),
     "window_states": [[7] x W] (what each window saw at step k),
     "logged_actions": [W] (learned logs only)}

Log times: a trial's ``/trial`` message at its start, step k at start + (k+1)*dt. The robot's
logs store no clock, so the start is a *stated synthetic clock*: the first trial at
:data:`SYNTHETIC_EPOCH` (2000-01-01T00:00:00Z), each next one a second after the previous one
ends (Foxglove's timeline shows them in turn). A trial that knows when it was recorded
(``extra["recorded_unix_s"]``, seconds since 1970) starts at that real time instead.

MCAP metadata records (what Foxglove and ``mcap`` list and search): one ``seasnake.trial`` per
trial, before its messages (string values: ``trial``, ``name``, ``robot``, ``controller``,
``source``, ``source_file``, ``date``, ``clock``, ``log_time_start``, ``steps``, ``seconds``,
``verified``), and one ``seasnake.clock`` at the end saying how the log times were made. They
are derived from the trial (nothing of the writing machine or moment), so the same trials give
the same bytes.
"""

from __future__ import annotations

import datetime
import hashlib
import io
import json
import math
import os
import struct
import tempfile
from collections.abc import Collection, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np
from mcap.exceptions import InvalidMagic, McapError
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from pydantic import ValidationError

from seasnake.common.codec import MAX_JSON_DEPTH, FrameError, load_json
from seasnake.common.shape_params import ShapeParams

PROFILE = "seasnake.trials"
FORMAT_VERSION = 1
TRIAL_TOPIC = "/trial"
STEP_TOPIC = "/step"
TRIAL_SCHEMA_NAME = "seasnake.Trial"
STEP_SCHEMA_NAME = "seasnake.TrialStep"
SOURCES = ("hardware", "sim")
CONTROLLERS = ("compliant", "learned", "policy")
_NS = 1_000_000_000
#: Where the synthetic clock of a database starts (log times, ns since 1970): 2000-01-01 UTC.
SYNTHETIC_EPOCH = 946_684_800 * _NS
TRIAL_METADATA = "seasnake.trial"
CLOCK_METADATA = "seasnake.clock"
# Decompression limits against "zip bombs" (a tiny zstd chunk can declare gigabytes): our own
# files expand about 4x, so 100x the file's size (at least 64 MiB) is generous for real data.
MAX_CHUNK_BYTES = 64 * 1024 * 1024
MAX_EXPANSION = 100


def _number_array(min_items: int | None = None, max_items: int | None = None) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "array", "items": {"type": "number"}}
    if min_items is not None:
        schema["minItems"] = min_items
    if max_items is not None:
        schema["maxItems"] = max_items
    return schema


TRIAL_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": TRIAL_SCHEMA_NAME,
    "description": "Metadata of one robot trial (hardware or simulated).",
    "type": "object",
    "required": [
        "format_version",
        "trial",
        "name",
        "source",
        "controller",
        "params",
        "steps",
        "initial_shape",
    ],
    "properties": {
        "format_version": {"type": "integer"},
        "trial": {"type": "integer", "minimum": 0, "description": "index in this file"},
        "name": {"type": "string"},
        "source": {"enum": list(SOURCES)},
        "controller": {"enum": list(CONTROLLERS)},
        "params": {"type": "object", "description": "ShapeParams fields"},
        "original_file": {"type": "string"},
        "reproduction_error": {"type": ["number", "null"]},
        "verified": {"type": "boolean"},
        "seed": {"type": ["integer", "null"]},
        "extra": {"type": "object"},
        "steps": {"type": "integer", "minimum": 0},
        "initial_shape": _number_array(),
        "has_logged_actions": {"type": "boolean"},
    },
}

#: The per-step arrays, in message (and content digest) order.
STEP_ARRAYS = (
    "tau_ext",
    "shape_force",
    "angles",
    "phase",
    "position",
    "desired_shape",
    "window_states",
)

STEP_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": STEP_SCHEMA_NAME,
    "description": "One control step of a trial.",
    "type": "object",
    "required": ["trial", "step", *STEP_ARRAYS],
    "properties": {
        "trial": {"type": "integer", "minimum": 0},
        "step": {"type": "integer", "minimum": 0},
        "tau_ext": _number_array(),
        "shape_force": _number_array(),
        "angles": _number_array(),
        "phase": {"type": "number"},
        "position": {
            "description": "metres, index 1 is height; null: motion capture lost",
            "oneOf": [_number_array(3, 3), {"type": "null"}],
        },
        "desired_shape": _number_array(),
        "window_states": {"type": "array", "items": _number_array(7, 7)},
        "logged_actions": {"type": "array", "items": {"type": "integer"}},
    },
}


class TrialDBError(ValueError):
    """A file or buffer that is not a (valid) seasnake trial database, or a trial that cannot be
    stored; the message says which and why."""


@dataclass(eq=False, kw_only=True)
class Trial:
    """One robot trial: metadata and n steps of per-step arrays (float64 unless noted).

    ``position`` rows of NaN mark motion-capture dropouts (a row with any NaN is all NaN).
    ``desired_shape[k]`` is x after step k (window shift included), ``initial_shape`` the x
    before step 0, ``window_states[k]`` the (W, 7) states the windows saw at step k, and
    ``logged_actions`` (int64, (n, W)) the actions of a learned-policy log.
    """

    name: str
    source: Literal["hardware", "sim"]
    controller: Literal["compliant", "learned", "policy"]
    params: ShapeParams
    tau_ext: np.ndarray
    shape_force: np.ndarray
    angles: np.ndarray
    phase: np.ndarray
    position: np.ndarray
    desired_shape: np.ndarray
    initial_shape: np.ndarray
    window_states: np.ndarray
    logged_actions: np.ndarray | None = None
    original_file: str = ""
    reproduction_error: float | None = None
    verified: bool = False
    seed: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise TrialDBError(f"trial {self.name!r}: source must be one of {SOURCES}")
        if self.controller not in CONTROLLERS:
            raise TrialDBError(f"trial {self.name!r}: controller must be one of {CONTROLLERS}")
        if not isinstance(self.params, ShapeParams):
            raise TrialDBError(f"trial {self.name!r}: params must be a ShapeParams")
        n_mod, w = self.params.n_modules, self.params.n_windows
        n = int(np.asarray(self.tau_ext).shape[0]) if np.ndim(self.tau_ext) >= 1 else -1
        expected = {
            "tau_ext": (n, n_mod),
            "shape_force": (n, 2 * w),
            "angles": (n, n_mod),
            "phase": (n,),
            "position": (n, 3),
            "desired_shape": (n, 2 * w),
            "initial_shape": (2 * w,),
            "window_states": (n, w, 7),
        }
        for name, shape in expected.items():
            value = np.array(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise TrialDBError(
                    f"trial {self.name!r}: {name} has shape {value.shape}, expected {shape}"
                )
            setattr(self, name, value)
        missing = np.isnan(self.position).any(axis=1)
        self.position[missing] = np.nan
        if self.logged_actions is not None:
            actions = np.asarray(self.logged_actions)
            if actions.shape != (n, w) or not np.issubdtype(actions.dtype, np.integer):
                raise TrialDBError(
                    f"trial {self.name!r}: logged_actions must be integers of shape {(n, w)}"
                )
            self.logged_actions = actions.astype(np.int64)
        if self.reproduction_error is not None:
            self.reproduction_error = float(self.reproduction_error)
        if self.seed is not None:
            self.seed = int(self.seed)
        self.verified = bool(self.verified)
        self.extra = dict(self.extra)

    @property
    def steps(self) -> int:
        """Number of control steps n."""
        return int(self.tau_ext.shape[0])

    def metadata(self) -> dict[str, Any]:
        """The JSON-ready metadata (without the file-local trial index)."""
        return {
            "name": self.name,
            "source": self.source,
            "controller": self.controller,
            "params": self.params.model_dump(mode="json"),
            "original_file": self.original_file,
            "reproduction_error": self.reproduction_error,
            "verified": self.verified,
            "seed": self.seed,
            "extra": self.extra,
            "steps": self.steps,
            "initial_shape": self.initial_shape.tolist(),
            "has_logged_actions": self.logged_actions is not None,
        }

    def content_digest(self) -> str:
        """sha256 over the metadata and every array: equal trials give equal digests, so a
        repeated ingest of the same trial can be recognised."""
        digest = hashlib.sha256()
        digest.update(json.dumps(self.metadata(), sort_keys=True).encode())
        for name in STEP_ARRAYS:
            value = np.nan_to_num(getattr(self, name), nan=0.0)
            digest.update(name.encode())
            digest.update(np.isnan(getattr(self, name)).tobytes())
            digest.update(np.ascontiguousarray(value, dtype="<f8").tobytes())
        if self.logged_actions is not None:
            digest.update(np.ascontiguousarray(self.logged_actions, dtype="<i8").tobytes())
        return digest.hexdigest()


# --------------------------------------------------------------------------- writing


def _dumps(value: dict[str, Any], what: str) -> bytes:
    try:
        return json.dumps(value, allow_nan=False, separators=(",", ":")).encode()
    except (TypeError, ValueError) as error:
        raise TrialDBError(f"{what} cannot be stored as JSON: {error}") from error


class TrialWriter:
    """Writes trials to one MCAP database (a path, written atomically, or a binary stream).

    ::

        with TrialWriter(Path("db.mcap")) as writer:
            for trial in trials:
                writer.add(trial)
    """

    def __init__(self, target: Path | str | BinaryIO) -> None:
        self._path: Path | None = None
        self._tmp: Path | None = None
        if isinstance(target, str | os.PathLike):
            self._path = Path(target)
            handle = tempfile.NamedTemporaryFile(  # noqa: SIM115 (closed in close()/abort())
                dir=self._path.parent, prefix=f".{self._path.name}.", suffix=".tmp", delete=False
            )
            self._tmp = Path(handle.name)
            self._stream: BinaryIO = handle
        else:
            self._stream = target
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="seasnake")
        trial_schema = self._writer.register_schema(
            TRIAL_SCHEMA_NAME, "jsonschema", json.dumps(TRIAL_SCHEMA).encode()
        )
        step_schema = self._writer.register_schema(
            STEP_SCHEMA_NAME, "jsonschema", json.dumps(STEP_SCHEMA).encode()
        )
        self._trial_channel = self._writer.register_channel(TRIAL_TOPIC, "json", trial_schema)
        self._step_channel = self._writer.register_channel(STEP_TOPIC, "json", step_schema)
        self._count = 0
        self._clock_ns = SYNTHETIC_EPOCH
        self._recorded = 0
        self._closed = False

    @property
    def count(self) -> int:
        """Trials written so far."""
        return self._count

    def add(self, trial: Trial) -> None:
        """Append one trial (its metadata message, then one message per step)."""
        if self._closed:
            raise TrialDBError("the trial writer is closed")
        index = self._count
        meta = {"format_version": FORMAT_VERSION, "trial": index, **trial.metadata()}
        payload = _dumps(meta, f"trial {trial.name!r} metadata")
        start, recorded = self._clock_ns, _recorded_ns(trial)
        if recorded is not None:
            start = recorded
            self._recorded += 1
        dt_ns = max(1, round(trial.params.dt * _NS))
        self._writer.add_metadata(TRIAL_METADATA, _trial_record(trial, index, start, dt_ns,
                                                                recorded is not None))  # fmt: skip
        self._writer.add_message(self._trial_channel, start, payload, start, sequence=index)
        missing = np.isnan(trial.position).any(axis=1)
        columns = {name: getattr(trial, name).tolist() for name in STEP_ARRAYS}
        actions = trial.logged_actions.tolist() if trial.logged_actions is not None else None
        for k in range(trial.steps):
            step: dict[str, Any] = {"trial": index, "step": k}
            for name, rows in columns.items():
                step[name] = rows[k]
            if missing[k]:
                step["position"] = None
            if actions is not None:
                step["logged_actions"] = actions[k]
            time_ns = start + (k + 1) * dt_ns
            self._writer.add_message(
                self._step_channel,
                time_ns,
                _dumps(step, f"trial {trial.name!r} step {k}"),
                time_ns,
                sequence=k,
            )
        self._clock_ns = max(self._clock_ns, start + (trial.steps + 1) * dt_ns + _NS)
        self._count += 1

    def close(self) -> None:
        """Finish the file (summary and index); a path target is renamed into place."""
        if self._closed:
            return
        self._closed = True
        self._writer.add_metadata(
            CLOCK_METADATA,
            {
                "log_time": "synthetic: the first trial at 2000-01-01T00:00:00Z, each next one "
                "1 s after the previous one ends, steps every dt; trials with a recording time "
                "start at it",
                "synthetic_epoch": _iso(SYNTHETIC_EPOCH),
                "trials": str(self._count),
                "trials_at_recorded_time": str(self._recorded),
            },
        )
        self._writer.finish()
        if self._path is not None and self._tmp is not None:
            self._stream.close()
            os.chmod(self._tmp, 0o666 & ~_umask())  # the temporary file was 0600: as open()
            os.replace(self._tmp, self._path)

    def abort(self) -> None:
        """Drop a path target's partial file (nothing is left at the target path)."""
        self._closed = True
        if self._path is not None and self._tmp is not None:
            self._stream.close()
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> TrialWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _iso(time_ns: int) -> str:
    moment = datetime.datetime.fromtimestamp(time_ns / _NS, tz=datetime.UTC)
    return moment.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _recorded_ns(trial: Trial) -> int | None:
    value = trial.extra.get("recorded_unix_s")
    if not isinstance(value, int | float) or isinstance(value, bool):
        return None
    return round(value * _NS) if 0 <= value < 2**63 / _NS else None  # NaN fails this too


def _trial_record(trial: Trial, index: int, start: int, dt_ns: int, recorded: bool) -> dict:
    """The trial's MCAP metadata record: what a person searching a recording looks for."""
    p = trial.params
    if recorded:
        date = _iso(start)
    elif trial.source == "hardware":
        date = "unknown: the robot's .snake logs store no date or clock"
    else:
        date = f"simulated (seed {trial.seed})" if trial.seed is not None else "simulated"
    return {
        "trial": str(index),
        "name": trial.name,
        "robot": f"SEA snake, {p.n_modules} modules, {p.n_windows} windows"
        + (" (PyBullet simulation)" if trial.source == "sim" else ""),
        "controller": trial.controller,
        "source": trial.source,
        "source_file": trial.original_file or "-",
        "date": date,
        "clock": "recorded" if recorded else "synthetic (see seasnake.clock)",
        "log_time_start": _iso(start),
        "steps": str(trial.steps),
        "seconds": f"{trial.steps * dt_ns / _NS:.2f}",
        "verified": "true" if trial.verified else "false",
    }


def write_trials(target: Path | str | BinaryIO, trials: Iterable[Trial]) -> int:
    """Write all ``trials`` to ``target``; returns how many were written."""
    with TrialWriter(target) as writer:
        for trial in trials:
            writer.add(trial)
        return writer.count


def trials_to_bytes(trials: Iterable[Trial]) -> bytes:
    """The database of ``trials`` as bytes (e.g. to upload to the replay server)."""
    buffer = io.BytesIO()
    write_trials(buffer, trials)
    return buffer.getvalue()


# --------------------------------------------------------------------------- reading


def _describe(source: Path | str | bytes | BinaryIO) -> str:
    if isinstance(source, str | os.PathLike):
        return str(source)
    if isinstance(source, bytes | bytearray | memoryview):
        return f"<{len(source)} bytes>"
    return "<stream>"


def _open(source: Path | str | bytes | BinaryIO) -> tuple[BinaryIO, bool]:
    if isinstance(source, str | os.PathLike):
        try:
            return open(source, "rb"), True
        except OSError as error:
            raise TrialDBError(f"{source}: cannot open ({error.strerror})") from error
    if isinstance(source, bytes | bytearray | memoryview):
        return io.BytesIO(bytes(source)), True
    return source, False


def _check_expansion(stream: BinaryIO, what: str) -> None:
    """Refuse a file whose chunks would decompress to far more than real trial data does.

    Reads the chunk records' declared sizes without decompressing anything, then rewinds.
    """
    start = stream.tell()
    size = stream.seek(0, os.SEEK_END) - start
    stream.seek(start)
    budget = max(MAX_CHUNK_BYTES, MAX_EXPANSION * size)
    total = 0
    for record in StreamReader(stream, emit_chunks=True, record_size_limit=size + 1).records:
        if not isinstance(record, Chunk):
            continue
        if record.compression not in ("", "zstd"):
            raise TrialDBError(f"{what}: unsupported chunk compression {record.compression!r}")
        total += record.uncompressed_size
        if record.uncompressed_size > MAX_CHUNK_BYTES or total > budget:
            raise TrialDBError(
                f"{what}: chunks would decompress to over {max(total, budget)} bytes "
                f"({size} bytes on disk): refused as a decompression bomb"
            )
    stream.seek(start)


def _messages(
    source: Path | str | bytes | BinaryIO, topics: list[str] | None = None
) -> Iterator[tuple[str, bytes]]:
    """(topic, raw JSON) in file order, after checking that this is a trial database."""
    what = _describe(source)
    stream, owned = _open(source)
    expected = {TRIAL_TOPIC: TRIAL_SCHEMA_NAME, STEP_TOPIC: STEP_SCHEMA_NAME}
    try:
        try:
            if stream.seekable():
                _check_expansion(stream, what)
            reader = make_reader(stream, validate_crcs=True)  # a flipped bit is an error
            header = reader.get_header()
            if header.profile != PROFILE:
                raise TrialDBError(
                    f"{what}: not a seasnake trial database (MCAP profile {header.profile!r})"
                )
            for schema, channel, message in reader.iter_messages(
                topics=topics, log_time_order=False
            ):
                if channel.topic not in expected:
                    continue
                if (
                    channel.message_encoding != "json"
                    or schema is None
                    or (schema.name != expected[channel.topic])
                ):
                    raise TrialDBError(f"{what}: channel {channel.topic} has the wrong schema")
                yield channel.topic, message.data
        except TrialDBError:
            raise
        except InvalidMagic:
            raise TrialDBError(f"{what}: not an MCAP file (wrong magic bytes)") from None
        except (
            McapError,
            struct.error,
            EOFError,
            OSError,
            ValueError,
            KeyError,
            OverflowError,
        ) as error:  # OverflowError: a garbled record length
            reason = str(error) or type(error).__name__
            raise TrialDBError(f"{what}: corrupt or not an MCAP file ({reason})") from error
        except Exception as error:  # zstd and other decoders raise their own types
            if type(error).__module__.split(".")[0] in ("zstandard", "lz4", "mcap"):
                raise TrialDBError(f"{what}: corrupt MCAP chunk ({error})") from error
            raise
    finally:
        if owned:
            stream.close()


def _decode(topic: str, data: bytes, what: str) -> dict[str, Any]:
    try:  # bounded: a message of 100,000 nested brackets is refused, not a RecursionError
        decoded = load_json(data, max_bytes=max(len(data), 1), max_depth=MAX_JSON_DEPTH)
    except FrameError as error:
        raise TrialDBError(f"{what}: {topic} message is not JSON ({error.detail})") from None
    if not isinstance(decoded, dict):
        raise TrialDBError(f"{what}: {topic} message is not an object")
    return decoded


def _array(values: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        array = np.array(values, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise TrialDBError(f"{what}: not numbers") from error
    if array.shape != shape:
        raise TrialDBError(f"{what}: shape {array.shape}, expected {shape}")
    return array


class _TrialBuilder:
    """Collects one trial's steps while reading."""

    def __init__(self, meta: dict[str, Any], what: str) -> None:
        self.what = what
        try:
            self.index = int(meta["trial"])
            self.steps = int(meta["steps"])
            if int(meta.get("format_version", -1)) != FORMAT_VERSION:
                raise TrialDBError(f"{what}: unsupported format version {meta['format_version']}")
            self.params = ShapeParams.model_validate(meta["params"])
        except (KeyError, TypeError, ValueError) as error:
            if isinstance(error, TrialDBError):
                raise
            raise TrialDBError(f"{what}: bad trial metadata ({error})") from error
        self.meta = meta
        self.rows: list[dict[str, Any]] = []

    def add(self, step: dict[str, Any]) -> None:
        if step.get("step") != len(self.rows):
            raise TrialDBError(
                f"{self.what}: trial {self.index} step {step.get('step')} out of order"
            )
        self.rows.append(step)

    def build(self) -> Trial:
        meta = self.meta
        name = str(meta.get("name", ""))
        what = f"{self.what}: trial {name!r}"
        if len(self.rows) != self.steps:
            raise TrialDBError(f"{what}: {len(self.rows)} steps stored, metadata says {self.steps}")
        p = self.params
        n, n_mod, w = self.steps, p.n_modules, p.n_windows
        try:
            rows = self.rows
            nan3 = [math.nan] * 3
            position = [nan3 if r["position"] is None else r["position"] for r in rows]
            actions = None
            if meta.get("has_logged_actions"):
                actions_f = _array([r["logged_actions"] for r in rows], (n, w), f"{what} actions")
                actions = actions_f.astype(np.int64)
            return Trial(
                name=name,
                source=meta["source"],
                controller=meta["controller"],
                params=p,
                tau_ext=_array([r["tau_ext"] for r in rows], (n, n_mod), f"{what} tau_ext"),
                shape_force=_array([r["shape_force"] for r in rows], (n, 2 * w), f"{what} force"),
                angles=_array([r["angles"] for r in rows], (n, n_mod), f"{what} angles"),
                phase=_array([r["phase"] for r in rows], (n,), f"{what} phase"),
                position=_array(position, (n, 3), f"{what} position"),
                desired_shape=_array(
                    [r["desired_shape"] for r in rows], (n, 2 * w), f"{what} desired_shape"
                ),
                initial_shape=_array(meta["initial_shape"], (2 * w,), f"{what} initial_shape"),
                window_states=_array(
                    [r["window_states"] for r in rows], (n, w, 7), f"{what} window_states"
                ),
                logged_actions=actions,
                original_file=str(meta.get("original_file", "")),
                reproduction_error=meta.get("reproduction_error"),
                verified=bool(meta.get("verified", False)),
                seed=meta.get("seed"),
                extra=dict(meta.get("extra") or {}),
            )
        except KeyError as error:
            raise TrialDBError(f"{what}: missing field {error}") from error
        except (TypeError, ValidationError) as error:
            raise TrialDBError(f"{what}: bad value ({error})") from error


def read_trials(
    source: Path | str | bytes | BinaryIO, names: Collection[str] | None = None
) -> Iterator[Trial]:
    """Every trial of a database (a path, its bytes, or a binary stream), in file order;
    with ``names``, only the trials of those names (the others' steps are not decoded).

    Raises :class:`TrialDBError` for a non-trial, truncated or corrupt database.
    """
    what = _describe(source)
    wanted = None if names is None else set(names)
    current: _TrialBuilder | None = None
    skipping = False
    for topic, data in _messages(source):
        if topic == TRIAL_TOPIC:
            if current is not None:
                yield current.build()
            meta = _decode(topic, data, what)
            skipping = wanted is not None and meta.get("name") not in wanted
            current = None if skipping else _TrialBuilder(meta, what)
        elif not skipping:
            decoded = _decode(topic, data, what)
            if current is None or decoded.get("trial") != current.index:
                raise TrialDBError(f"{what}: step of trial {decoded.get('trial')} out of place")
            current.add(decoded)
    if current is not None:
        yield current.build()


def trial_infos(source: Path | str | bytes | BinaryIO) -> list[dict[str, Any]]:
    """The metadata of every trial (no steps decoded), in file order."""
    what = _describe(source)
    infos = []
    for topic, data in _messages(source, topics=[TRIAL_TOPIC]):
        info = _decode(topic, data, what)
        for key in ("name", "source", "controller", "steps"):
            if key not in info:
                raise TrialDBError(f"{what}: trial metadata lacks {key!r}")
        infos.append(info)
    return infos


def merge_trials(into: Path, sources: Iterable[Path], *, skip_torn: bool = False) -> int:
    """``into`` := its own trials, then each source's trials whose name it does not hold yet
    (written to ``<into>.merge`` and renamed over ``into``, so a crash leaves ``into`` as it
    was); returns how many trials were added. With ``skip_torn`` a source that does not read
    (a part a killed writer left half-written) is passed over instead of raising
    :class:`TrialDBError`. The sources are left for the caller to remove."""
    into = Path(into)
    sources = [Path(source) for source in sources if Path(source).is_file()]
    if not sources:
        return 0
    have = {info["name"] for info in trial_infos(into)} if into.is_file() else set()
    added = 0
    merged = into.with_name(into.name + ".merge")
    with TrialWriter(merged) as writer:
        if into.is_file():
            for trial in read_trials(into):
                writer.add(trial)
        for source in sources:
            try:
                for trial in read_trials(source):
                    if trial.name not in have:
                        have.add(trial.name)
                        writer.add(trial)
                        added += 1
            except TrialDBError:
                if not skip_torn:
                    raise
    merged.replace(into)
    return added


def _umask() -> int:
    """This process's umask (from /proc: setting it to read it would race other threads)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    return 0o022

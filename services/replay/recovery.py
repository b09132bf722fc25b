"""Rebuilding the server's state from its data directory after a restart or a crash.

Each transition segment is scanned record by record (the MCAP framing: opcode, u64 length,
body). A segment whose writer was killed has no summary or footer and may end in a partial
record: every complete message before that point is recovered, the lost tail is reported in
bytes, and the segment is rewritten as a complete MCAP file (so any reader opens it). Acked
inserts are never in the lost tail: they were fsynced before their ack.

A file that is *corrupt* (not MCAP, an unknown record opcode, a bad chunk CRC, a foreign
schema, a record that does not decode) is moved to ``<data>/quarantine/`` next to a
``.reason`` file, and the rest loads.
"""

from __future__ import annotations

import io
import logging
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from seasnake.services.replay.records import (
    SCHEMA_BYTES,
    SCHEMA_NAME,
    TOPIC,
    RecordError,
    TransitionBlock,
    decode_record,
)
from seasnake.services.replay.storage import (
    PROFILE,
    QUARANTINE_DIR,
    SEGMENT_DIR,
    SEGMENT_PATTERN,
    TRIAL_DIR,
    TRIAL_PATTERN,
    fsync_dir,
    numbered,
)

if TYPE_CHECKING:
    from seasnake.common.trial_db import Trial

log = logging.getLogger("seasnake.replay.recovery")

MAGIC = b"\x89MCAP0\r\n"
_RECORD_PREFIX = struct.Struct("<BQ")
_OPCODES = frozenset(int(opcode) for opcode in Opcode)


class CorruptSegment(ValueError):
    """A segment that cannot be trusted at all (quarantined, not partially loaded)."""


@dataclass
class SegmentScan:
    """What one segment holds: its complete messages, and whether its end was intact."""

    messages: list[Message] = field(default_factory=list)
    blocks: list[TransitionBlock] = field(default_factory=list)
    complete: bool = False
    lost_bytes: int = 0


def _parse(opcode: int, body: bytes) -> Any:
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(body))
    if opcode == Opcode.CHUNK:
        return Chunk.read(stream)
    return None


def scan_segment(data: bytes) -> SegmentScan:
    """Recover every complete message of a segment's bytes; raise :class:`CorruptSegment`."""
    scan = SegmentScan()
    if len(data) < len(MAGIC):
        if MAGIC.startswith(data):
            scan.lost_bytes = len(data)
            return scan
        raise CorruptSegment("not an MCAP file (bad magic)")
    if not data.startswith(MAGIC):
        raise CorruptSegment("not an MCAP file (bad magic)")
    channels: set[int] = set()
    position = len(MAGIC)
    while position < len(data):
        if data[position] not in _OPCODES:
            raise CorruptSegment(f"unknown record opcode {data[position]:#x} at byte {position}")
        if position + _RECORD_PREFIX.size > len(data):
            break
        opcode, length = _RECORD_PREFIX.unpack_from(data, position)
        end = position + _RECORD_PREFIX.size + length
        if end > len(data):
            break
        body = data[position + _RECORD_PREFIX.size : end]
        try:
            record = _parse(opcode, body)
            inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else []
        except Exception as exc:  # mcap raises assorted errors on garbage; all mean corrupt
            raise CorruptSegment(f"record at byte {position} does not parse: {exc}") from None
        for item in inner if isinstance(record, Chunk) else [record]:
            if isinstance(item, Schema) and item.name != SCHEMA_NAME:
                raise CorruptSegment(f"foreign schema {item.name!r}")
            if isinstance(item, Channel):
                if item.topic != TOPIC:
                    raise CorruptSegment(f"foreign channel {item.topic!r}")
                channels.add(item.id)
            if isinstance(item, Message):
                if item.channel_id not in channels:
                    raise CorruptSegment(f"message on unknown channel {item.channel_id}")
                try:
                    scan.blocks.append(decode_record(item.data))
                except RecordError as exc:
                    raise CorruptSegment(str(exc)) from None
                scan.messages.append(item)
        position = end
        if opcode == Opcode.FOOTER:
            scan.complete = data[position:] == MAGIC
            if not scan.complete:
                raise CorruptSegment("bytes after the footer are not the closing magic")
            return scan
    scan.lost_bytes = len(data) - position
    return scan


def rewrite_segment(path: Path, messages: list[Message]) -> None:
    """Replace ``path`` by a complete MCAP segment holding ``messages`` (atomic rename)."""
    temporary = path.with_name(path.name + ".repair")
    with open(temporary, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start(profile=PROFILE, library="seasnake-replay")
        schema = writer.register_schema(SCHEMA_NAME, "jsonschema", SCHEMA_BYTES)
        channel = writer.register_channel(TOPIC, "json", schema)
        for message in messages:
            writer.add_message(
                channel,
                log_time=message.log_time,
                publish_time=message.publish_time,
                data=message.data,
                sequence=message.sequence,
            )
        writer.finish()
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(temporary, path)
    fsync_dir(path.parent)


def quarantine(data_dir: Path, path: Path, reason: str) -> Path:
    """Move ``path`` out of the way, with the reason beside it; return where it went."""
    target_dir = data_dir / QUARANTINE_DIR
    target_dir.mkdir(parents=True, exist_ok=True)
    target = target_dir / path.name
    if target.exists():
        target = target_dir / f"{path.stem}-{time.time_ns()}{path.suffix}"
    os.replace(path, target)
    target.with_name(target.name + ".reason").write_text(reason + "\n")
    fsync_dir(target_dir)
    log.warning("quarantined %s: %s", path, reason)
    return target


@dataclass
class RecoveryReport:
    """What a restart found: recovered data, repaired tails, quarantined files."""

    blocks: list[TransitionBlock] = field(default_factory=list)
    trials: list[Trial] = field(default_factory=list)
    segments: int = 0
    trial_files: int = 0
    #: transitions found in the segments (kept when the server drops ``blocks`` after indexing)
    transitions: int = 0
    truncated: list[dict[str, Any]] = field(default_factory=list)
    quarantined: list[dict[str, str]] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def summary(self) -> dict[str, Any]:
        """JSON-ready report (the blocks and trials themselves left out)."""
        return {
            "segments": self.segments,
            "trial_files": self.trial_files,
            "transitions": self.transitions,
            "trials": len(self.trials),
            "truncated": self.truncated,
            "quarantined": self.quarantined,
            "removed": self.removed,
            "seconds": round(self.seconds, 3),
        }


def _recover_segments(data_dir: Path, report: RecoveryReport) -> None:
    directory = data_dir / SEGMENT_DIR
    if not directory.is_dir():
        return
    for leftover in sorted(directory.glob("*.repair")):
        leftover.unlink()
        report.removed.append(str(leftover))
    for _, path in numbered(directory, SEGMENT_PATTERN):
        try:
            scan = scan_segment(path.read_bytes())
        except CorruptSegment as exc:
            quarantine(data_dir, path, str(exc))
            report.quarantined.append({"file": str(path), "reason": str(exc)})
            continue
        if not scan.complete:
            report.truncated.append(
                {"file": str(path), "messages": len(scan.messages), "lost_bytes": scan.lost_bytes}
            )
            log.warning(
                "segment %s had no footer: recovered %d messages, lost a %d-byte tail",
                path,
                len(scan.messages),
                scan.lost_bytes,
            )
            if not scan.messages:
                path.unlink()
                report.removed.append(str(path))
                continue
            rewrite_segment(path, scan.messages)
        report.segments += 1
        report.blocks.extend(scan.blocks)
        report.transitions += sum(block.count for block in scan.blocks)


def _recover_trials(data_dir: Path, report: RecoveryReport) -> None:
    directory = data_dir / TRIAL_DIR
    if not directory.is_dir():
        return
    from seasnake.common.trial_db import TrialDBError, read_trials

    for leftover in sorted(directory.glob("*.tmp")):
        leftover.unlink()
        report.removed.append(str(leftover))
    for _, path in numbered(directory, TRIAL_PATTERN):
        try:
            trials = list(read_trials(path))
        except TrialDBError as exc:
            quarantine(data_dir, path, str(exc))
            report.quarantined.append({"file": str(path), "reason": str(exc)})
            continue
        report.trial_files += 1
        report.trials.extend(trials)


def recover(data_dir: Path) -> RecoveryReport:
    """Scan ``data_dir``: repair torn segments, quarantine corrupt files, load the rest."""
    started = time.perf_counter()
    report = RecoveryReport()
    _recover_segments(data_dir, report)
    _recover_trials(data_dir, report)
    report.seconds = time.perf_counter() - started
    return report

"""Durable files: rotating MCAP segments of online transitions, and one trial file per ingest.

Ack policy (group commit): the writer thread writes every insert it has queued (up to
``group_commit_max``) as MCAP messages, then finishes the chunk, flushes and ``fsync``\\ s the
file once, and only then replies to those inserts. An acknowledged insert is on disk; kill -9
(or a power cut after the fsync) cannot lose it. Many inserts share one fsync, which is what
makes the acknowledged rate high.

A segment is rotated (finished with its summary and footer, fsynced, closed) before a record
would take it past ``segment_bytes`` (within a group commit too; a record larger than that gets a
segment of its own), and after a commit that reached it; the next segment gets the next
number. A new segment's directory entry is fsynced before any insert into it is acknowledged.
After a restart the server never appends to an old segment: it starts a new one (recovery
repairs a footerless segment first).

Trials are written with the trial format of :mod:`seasnake.common.trial_db` to a temporary name,
fsynced, then renamed into place (and the directory fsynced): a trial file is either complete
or absent.
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterable
from pathlib import Path
from typing import IO, TYPE_CHECKING

from mcap.writer import CompressionType, Writer

from seasnake.services.replay.records import (
    SCHEMA_BYTES,
    SCHEMA_NAME,
    TOPIC,
    TransitionBlock,
    encode_record,
)

if TYPE_CHECKING:
    from seasnake.common.trial_db import Trial

SEGMENT_DIR = "transitions"
TRIAL_DIR = "trials"
QUARANTINE_DIR = "quarantine"
SEGMENT_PATTERN = re.compile(r"^transitions-(\d{6,})\.mcap$")
TRIAL_PATTERN = re.compile(r"^trials-(\d{6,})\.mcap$")
PROFILE = "seasnake-replay"


def fsync_dir(directory: Path) -> None:
    """Make a file's creation or rename in ``directory`` durable."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def numbered(directory: Path, pattern: re.Pattern[str]) -> list[tuple[int, Path]]:
    """The files in ``directory`` named by ``pattern``, by number."""
    if not directory.is_dir():
        return []
    found = []
    for path in directory.iterdir():
        match = pattern.match(path.name)
        if match:
            found.append((int(match.group(1)), path))
    return sorted(found)


class SegmentWriter:
    """Appends transition blocks to the current MCAP segment; rotates by size."""

    def __init__(self, directory: Path, segment_bytes: int) -> None:
        self.directory = directory
        self.segment_bytes = segment_bytes
        self.directory.mkdir(parents=True, exist_ok=True)
        existing = numbered(directory, SEGMENT_PATTERN)
        self._next_number = existing[-1][0] + 1 if existing else 0
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._segment_written = 0  # record bytes in the open segment
        self._channel = 0
        self._sequence = 0
        self.path: Path | None = None
        self.rotations = 0
        self.fsyncs = 0  # of segment data (status: a stream that is never fsynced shows here)

    def _open(self) -> None:
        self.path = self.directory / f"transitions-{self._next_number:06d}.mcap"
        self._next_number += 1
        self._file = open(self.path, "xb")  # noqa: SIM115 (lives as long as the segment)
        self._writer = Writer(
            self._file, compression=CompressionType.NONE, chunk_size=4 * 1024 * 1024
        )
        self._segment_written = 0
        self._writer.start(profile=PROFILE, library="seasnake-replay")
        schema = self._writer.register_schema(SCHEMA_NAME, "jsonschema", SCHEMA_BYTES)
        self._channel = self._writer.register_channel(TOPIC, "json", schema)
        self._writer.flush()
        os.fsync(self._file.fileno())
        fsync_dir(self.directory)

    def write(self, blocks: Iterable[TransitionBlock]) -> int:
        """Queue ``blocks`` into the segment (not yet durable); return the bytes encoded."""
        if self._writer is None:
            self._open()
        assert self._writer is not None
        written = 0
        now = time.time_ns()
        for block in blocks:
            data = encode_record(block)
            if self._segment_written and self._segment_written + len(data) > self.segment_bytes:
                self._finish()  # honour segment_bytes within a group too (issue 25)
                self.rotations += 1
                self._open()
            assert self._writer is not None
            self._segment_written += len(data)
            self._writer.add_message(
                self._channel, log_time=now, publish_time=now, data=data, sequence=self._sequence
            )
            self._sequence = (self._sequence + 1) % 2**32
            written += len(data)
        return written

    def commit(self, fsync: bool = True) -> None:
        """Finish the chunk in progress and flush it (and fsync it: the ack point)."""
        if self._writer is None or self._file is None:
            return
        self._writer.flush()
        if fsync:
            os.fsync(self._file.fileno())
            self.fsyncs += 1
        if self._file.tell() >= self.segment_bytes:
            self._finish()
            self.rotations += 1

    def _finish(self) -> None:
        if self._writer is None or self._file is None:
            return
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self.fsyncs += 1
        self._file.close()
        self._writer = None
        self._file = None

    def close(self) -> None:
        """Finish the current segment (summary and footer written, fsynced)."""
        self._finish()


class TrialFiles:
    """Writes each accepted group of trials as one complete trial database file."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.directory.mkdir(parents=True, exist_ok=True)
        existing = numbered(directory, TRIAL_PATTERN)
        self._next_number = existing[-1][0] + 1 if existing else 0

    def write(self, trials: list[Trial]) -> Path:
        """Write ``trials`` durably (temporary file, fsync, rename, fsync dir); return the path."""
        from seasnake.common.trial_db import TrialWriter

        final = self.directory / f"trials-{self._next_number:06d}.mcap"
        self._next_number += 1
        temporary = final.with_name(final.name + ".tmp")
        with open(temporary, "wb") as stream:
            with TrialWriter(stream) as writer:
                for trial in trials:
                    writer.add(trial)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, final)
        fsync_dir(self.directory)
        return final

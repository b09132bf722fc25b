"""The trial path: uploads (``replay/trials``) and ingests by path (``replay/ingest``) into the
episode table, each new trial stored once (by content digest) in a new trial file first.

A trial whose name is taken by a different trial is refused with an error naming it; a trial
seen before (same digest) is a duplicate, never stored twice. Trials are written durably
(:class:`~seasnake.services.replay.storage.TrialFiles`) before they are indexed or
acknowledged.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from seasnake.common.codec import FrameError, decode, encode, require
from seasnake.common.messages.replay import InsertAck, TrialUpload
from seasnake.services.replay.ingest import load_files, load_paths
from seasnake.services.replay.ingest_request import REFUSED, ImportRoot, parse_ingest_request
from seasnake.services.replay.metrics import Rejections
from seasnake.services.replay.storage import TrialFiles
from seasnake.services.replay.stores import TrialStore
from seasnake.services.replay.tables import Table

if TYPE_CHECKING:
    from seasnake.common.trial_db import Trial

log = logging.getLogger("seasnake.replay")


@dataclass
class StoreResult:
    stored: list[str]
    duplicates: list[str]
    errors: list[str]


class TrialPath:
    """Stores trials in files and the episode table; answers uploads and ingest requests."""

    def __init__(
        self,
        table: Table[TrialStore],
        files: TrialFiles,
        rejected: Rejections,
        max_frame_bytes: int,
    ) -> None:
        self.table = table
        self.files = files
        self.rejected = rejected
        self.max_frame_bytes = max_frame_bytes
        self.ingest_errors: list[str] = []

    def handle_upload(self, payload: bytes, sender: str | None = None) -> bytes:
        """An ``InsertAck`` frame for one ``TrialUpload`` frame (``sender``: the identity the bus
        vouches for, when known; an upload under another ``actor_id`` is refused)."""
        from seasnake.common.trial_db import TrialDBError, read_trials

        try:
            header, arrays = decode(payload, TrialUpload, max_bytes=self.max_frame_bytes)
            if sender is not None and header.actor_id != sender:
                raise FrameError(
                    "identity_mismatch", f"actor_id {header.actor_id!r} sent as {sender!r}"
                )
            data = require(arrays, "mcap", dtype="|u1", shape=(None,))
            trials = list(read_trials(data.tobytes()))
        except FrameError as exc:
            self.rejected.add(exc.reason)
            return encode(InsertAck(status="rejected", reason=exc.reason, detail=exc.detail))
        except TrialDBError as exc:
            self.rejected.add("bad_trials")
            return encode(InsertAck(status="rejected", reason="bad_trials", detail=str(exc)))
        result = self.store(trials)
        if result.errors:
            reason = "bad_trials"  # the episode table counts signature reasons on its own
            self.rejected.add(reason)
            return encode(
                InsertAck(
                    status="rejected",
                    actor_id=header.actor_id,
                    seq=header.seq,
                    count=len(result.stored),
                    reason=reason,
                    detail="; ".join(result.errors)[:2000],
                )
            )
        status = "stored" if result.stored or not result.duplicates else "duplicate"
        return encode(
            InsertAck(
                status=status, actor_id=header.actor_id, seq=header.seq, count=len(result.stored)
            )
        )

    def handle_ingest(self, payload: bytes, root: ImportRoot | None) -> dict[str, Any]:
        """The JSON report of one ingest request ``{"paths": [...], "allow_unverified": b}``.

        ``root``: the import root a request from the bus is confined to (an :class:`ImportRoot`
        that is off refuses every path); ``None`` only for the operator's own ``--ingest``
        paths at start. A path refused by the root is answered :data:`REFUSED`, whatever the
        reason (outside, missing, not a trial file), and counted ``ingest_refused``.
        """
        try:
            request = parse_ingest_request(payload)
        except FrameError as exc:
            self.rejected.add("bad_request")
            return {"error": f"bad_request: {exc.detail}"}
        refused: list[str] = []
        if root is None:
            loaded = load_paths([Path(p) for p in request.paths], request.allow_unverified)
        else:
            try:
                selection = root.select(request.paths)
            except FrameError as exc:
                self.rejected.add("bad_request")
                return {"error": f"bad_request: {exc.detail}"}
            refused = [f"{path}: {REFUSED}" for path in selection.refused]
            if refused:
                self.rejected.add("ingest_refused")
            loaded = load_files(selection.files, request.allow_unverified)
        result = self.store(loaded.trials)
        errors = refused + loaded.errors + result.errors
        for error in errors:
            log.warning("ingest: %s", error)
        self.ingest_errors = (self.ingest_errors + errors)[-20:]
        log.info(
            "ingested %d files: %d trials stored, %d duplicates, %d errors",
            loaded.files,
            len(result.stored),
            len(result.duplicates),
            len(errors),
        )
        return {
            "files": loaded.files,
            "stored": result.stored,
            "duplicates": result.duplicates,
            "errors": errors,
        }

    def store(self, trials: list[Trial]) -> StoreResult:
        """Store the trials not seen before (by content) in one new file, then index them."""
        result = StoreResult([], [], [])
        fresh: list[tuple[Trial, str]] = []
        names: set[str] = set()
        index = self.table.store.index
        for trial in trials:
            digest = trial.content_digest()
            if index.has_digest(digest) or any(d == digest for _, d in fresh):
                result.duplicates.append(trial.name)
                continue
            if index.has_name(trial.name) or trial.name in names:
                result.errors.append(
                    f"trial {trial.name!r}: a different trial with this name is stored"
                )
                continue
            try:
                self.table.check((trial, digest))
            except FrameError as exc:
                result.errors.append(f"trial {trial.name!r}: {exc.reason}: {exc.detail}")
                continue
            fresh.append((trial, digest))
            names.add(trial.name)
        if fresh:
            try:
                self.files.write([trial for trial, _ in fresh])
            except (OSError, ValueError) as exc:
                result.errors.append(f"storing {len(fresh)} trials failed: {exc}")
                return result
            self.table.insert(fresh)
            result.stored = [trial.name for trial, _ in fresh]
        return result

    def index_recovered(self, trials: list[Trial]) -> None:
        """Index trials read back from the data directory (already stored)."""
        self.table.insert([(trial, trial.content_digest()) for trial in trials])

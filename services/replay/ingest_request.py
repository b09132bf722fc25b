"""The ``replay/ingest`` request, parsed before use, and the import root it may read below.

A request is strict JSON ``{"paths": [str, ...], "allow_unverified": bool}`` (``"paths": "/etc"``
is refused: a string is not a list of paths, it was once walked character by character). Every
path is resolved (symlinks and ``..`` included) and must lie below the server's import root;
whatever a path names outside it, or does not exist, or is not a trial file, the asker gets the
same answer, so a stranger learns nothing about the server's filesystem. Without an import root
ingesting by path is off.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, ValidationError

from seasnake.common.codec import FrameError, load_json

SUFFIXES = (".mcap", ".snake")
MAX_REQUEST_BYTES = 256 * 1024
MAX_PATHS = 256
MAX_FILES = 4096
#: The one answer for a path that cannot be ingested, whatever the reason.
REFUSED = "not an importable trial file below the import root"


class IngestRequest(BaseModel):
    """What a ``replay/ingest`` query carries."""

    model_config = ConfigDict(extra="forbid", strict=True)

    paths: list[Annotated[str, StringConstraints(min_length=1, max_length=4096)]] = Field(
        min_length=1, max_length=MAX_PATHS
    )
    allow_unverified: bool = False


def parse_ingest_request(payload: bytes) -> IngestRequest:
    """Parse a request; raise :class:`FrameError` with reason ``bad_request`` otherwise."""
    try:
        value = load_json(payload, max_bytes=MAX_REQUEST_BYTES, max_depth=4)
    except FrameError as exc:
        raise FrameError("bad_request", exc.detail) from None
    try:
        return IngestRequest.model_validate(value)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(part) for part in first["loc"]) or "request"
        raise FrameError(
            "bad_request", f'{where}: {first["msg"]} (expected {{"paths": ["..."]}})'
        ) from None


@dataclass
class Selection:
    """The trial files a request names below the root, and the requested paths refused."""

    files: list[Path] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)


class ImportRoot:
    """The folder below which ``replay/ingest`` may read; ``None``: ingest by path is off."""

    def __init__(self, root: Path | None) -> None:
        self.root = root.resolve() if root is not None else None

    @property
    def enabled(self) -> bool:
        return self.root is not None

    def _inside(self, path: Path) -> Path | None:
        assert self.root is not None
        try:
            resolved = (self.root / path).resolve()
        except (OSError, RuntimeError, ValueError):  # a symlink loop, an embedded NUL byte
            return None
        return resolved if resolved.is_relative_to(self.root) else None

    def select(self, requested: list[str]) -> Selection:
        """Resolve each requested path (relative ones against the root) to trial files."""
        selection = Selection()
        if self.root is None:
            selection.refused = list(requested)
            return selection
        for text in requested:
            found = self._files(text)
            if found:
                selection.files.extend(found)
            else:
                selection.refused.append(text)
            if len(selection.files) > MAX_FILES:
                raise FrameError("bad_request", f"more than {MAX_FILES} files in one request")
        return selection

    def _files(self, text: str) -> list[Path]:
        path = self._inside(Path(text))
        if path is None:
            return []
        try:
            if path.is_file():
                return [path] if path.suffix in SUFFIXES else []
            if not path.is_dir():
                return []
        except OSError:
            return []
        files: list[Path] = []
        # os.walk: unreadable folders are skipped (onerror), symlinked folders are not followed
        for folder, dirs, names in os.walk(path, onerror=lambda _: None):
            dirs.sort()
            for name in sorted(names):
                if name.endswith(SUFFIXES):
                    inside = self._inside(Path(folder) / name)
                    if inside is not None and inside.is_file():
                        files.append(inside)
            if len(files) > MAX_FILES:
                break
        return files

"""Resumable stages: each writes one output file last, and is skipped when that file exists.

A stage's wall-clock goes to ``stages.json`` in the output folder (kept across resumed runs), so
the time of every stage is known however many invocations it took to finish.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from seasnake.common.progress import format_seconds


def write_json(path: Path, document: Any) -> None:
    """Write ``document`` atomically (aside, then renamed): a reader never sees half a file.
    NaN and infinities are written as null (JSON has no such numbers)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    aside = path.with_name(f".{path.name}.tmp")
    aside.write_text(json.dumps(_clean(document), indent=2) + "\n")
    os.replace(aside, path)


def read_json(path: Path) -> Any:
    return json.loads(path.read_text())


def _clean(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def sha256_of(path: Path) -> str:
    import hashlib

    digest = hashlib.sha256()
    with path.open("rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def bind_source(out: Path, source: dict[str, Any]) -> None:
    """Refuse to resume ``out`` from anything else than what its stages were made from.

    A command that builds on another run's output (ablations, online learning) records that
    source (``source.json``: its path, the hashes of what it reads) when it first writes to
    ``out``, and every later invocation must name the same: otherwise a variant finished on an
    earlier run, or a checkpoint of another simulator, would be resumed as if it were this one's.
    A folder with anything in it but no record is refused too (made before the record existed,
    or by something else)."""
    path = out / "source.json"
    wanted = _clean(source)
    if path.is_file():
        recorded = read_json(path)
        if recorded != wanted:
            raise ValueError(
                f"{out} holds stages made from another source ({path}: {recorded}, now {wanted});"
                " choose a new --out"
            )
        return
    if out.is_dir() and any(out.iterdir()):
        raise ValueError(f"{out} is not empty and records no source; choose a new --out")
    write_json(path, wanted)


class StageRunner:
    """Runs named stages in order, skipping those whose output exists, timing the others."""

    def __init__(self, out: Path, echo: Callable[[str], None] = print) -> None:
        self.out = out
        self.echo = echo
        self.times_path = out / "stages.json"
        self.times: dict[str, Any] = read_json(self.times_path) if self.times_path.is_file() else {}

    def run(self, name: str, output: Path, body: Callable[[], Any]) -> Any:
        """``body()`` unless ``output`` exists; returns ``output``'s JSON when it is a JSON file."""
        if output.exists():
            self.echo(f"[{name}] done before ({output.relative_to(self.out)}), skipped")
        else:
            self.echo(f"[{name}] running ...")
            started = time.time()
            t0 = time.monotonic()
            body()
            seconds = time.monotonic() - t0
            if not output.exists():
                raise RuntimeError(f"stage {name} finished without writing {output}")
            entry = self.times.get(name, {})
            self.times[name] = {
                "seconds": round(float(entry.get("seconds", 0.0)) + seconds, 1),
                "started_at": entry.get("started_at", started),
                "finished_at": time.time(),
                "runs": int(entry.get("runs", 0)) + 1,
            }
            write_json(self.times_path, self.times)
            self.echo(f"[{name}] done in {format_seconds(seconds)}")
        return read_json(output) if output.suffix == ".json" else None

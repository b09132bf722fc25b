"""Turning paths into trials: trial databases (``.mcap``) and legacy robot logs (``.snake``).

A folder is searched recursively for both kinds. Each file either yields its trials or one
error line naming it (the importers' own messages); a bad file never stops the others.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from seasnake.common.trial_db import Trial

SUFFIXES = (".mcap", ".snake")


@dataclass
class LoadedTrials:
    trials: list[Trial] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    files: int = 0


def expand(paths: list[Path]) -> tuple[list[Path], list[str]]:
    """The trial files named by ``paths`` (folders searched recursively), and missing paths."""
    files: list[Path] = []
    errors: list[str] = []
    for path in paths:
        if path.is_dir():
            files.extend(sorted(p for p in path.rglob("*") if p.is_file() and p.suffix in SUFFIXES))
        elif path.is_file():
            files.append(path)
        else:
            errors.append(f"{path}: no such file or folder")
    return files, errors


def load_file(path: Path, allow_unverified: bool = False) -> list[Trial]:
    """The trials of one file; raises ``ValueError`` (the importers' errors) when it is bad."""
    if path.suffix == ".snake":
        from seasnake.common.hardware_import import import_snake_file

        return [import_snake_file(path, allow_unverified=allow_unverified)]
    if path.suffix == ".mcap":
        from seasnake.common.trial_db import read_trials

        return list(read_trials(path))
    raise ValueError(f"{path}: not a trial file (expected .mcap or .snake)")


def load_paths(paths: list[Path], allow_unverified: bool = False) -> LoadedTrials:
    """Load every trial file under ``paths``, collecting one error line per bad file."""
    files, errors = expand(paths)
    loaded = load_files(files, allow_unverified)
    loaded.errors[:0] = errors
    return loaded


def load_files(files: list[Path], allow_unverified: bool = False) -> LoadedTrials:
    """Load these trial files, collecting one error line per bad file."""
    loaded = LoadedTrials(files=len(files))
    for path in files:
        try:
            loaded.trials.extend(load_file(path, allow_unverified=allow_unverified))
        except (ValueError, OSError) as exc:
            loaded.errors.append(str(exc) if str(path) in str(exc) else f"{path}: {exc}")
    return loaded

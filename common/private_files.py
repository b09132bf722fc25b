"""Run data is private to its user (issue 25): a run directory 0700, everything under it
0700 (folders) / 0600 (files).

:func:`make_private` sets the process's umask to ``0o077`` (every file and folder it, and every
child it starts, creates afterwards is private) and takes group and other permissions off what
the folder already holds (a run directory that is reused).
"""

from __future__ import annotations

import contextlib
import os
import stat
from pathlib import Path

PRIVATE_UMASK = 0o077


def make_private(run_dir: Path) -> None:
    """Create ``run_dir`` (0700) and make it and its contents private; set the umask."""
    os.umask(PRIVATE_UMASK)
    run_dir.mkdir(parents=True, exist_ok=True)
    for root, dirs, files in os.walk(run_dir):
        for name in (*dirs, *files):
            _strip(Path(root) / name)
    _strip(run_dir)


def _strip(path: Path) -> None:
    try:
        mode = path.lstat().st_mode
    except OSError:
        return
    if stat.S_ISLNK(mode) or not mode & 0o077:
        return
    with contextlib.suppress(OSError):  # not ours: left (the walk is best effort, the umask not)
        path.chmod(stat.S_IMODE(mode) & ~0o077)


def loose_files(run_dir: Path) -> list[str]:
    """Paths under ``run_dir`` (itself included) that group or others may access."""
    found = []
    for root, dirs, files in os.walk(run_dir):
        for name in (*dirs, *files):
            path = Path(root) / name
            if not path.is_symlink() and path.lstat().st_mode & 0o077:
                found.append(str(path))
    if run_dir.stat().st_mode & 0o077:
        found.append(str(run_dir))
    return found

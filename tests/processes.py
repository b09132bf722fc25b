"""Helpers for tests that run real service processes: start, wait on conditions, stop."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")
REPO = Path(__file__).resolve().parents[1]


def start(args: Sequence[str], env: dict[str, str] | None = None, **kw) -> subprocess.Popen:
    """Start ``python -m ...`` style args (a list) in its own process group, output captured."""
    return subprocess.Popen(
        [sys.executable, *args],
        cwd=kw.pop("cwd", REPO),
        env=env,
        stdout=kw.pop("stdout", subprocess.PIPE),
        stderr=kw.pop("stderr", subprocess.STDOUT),
        start_new_session=True,
        **kw,
    )


def wait_until(
    condition: Callable[[], T | None],
    deadline_s: float = 30.0,
    interval_s: float = 0.1,
    what: str = "condition",
) -> T:
    """Poll ``condition`` until it returns something truthy; fail after ``deadline_s``."""
    end = time.monotonic() + deadline_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {deadline_s} s waiting for {what}")
        time.sleep(interval_s)


def stop(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 20.0) -> str:
    """Signal the process group, wait, kill if needed; return its captured output."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=10)
    return (out or b"").decode(errors="replace") if isinstance(out, bytes) else (out or "")

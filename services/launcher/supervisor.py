"""Starting, watching, restarting and stopping the session's processes: no orphans, ever.

Each process runs in its own process group (so a stop reaches its children too) and asks the
kernel, through ``prctl(PR_SET_PDEATHSIG, SIGTERM)``, to be terminated if the launcher dies
without stopping it (even by SIGKILL). Output goes to one log file per process under the run
directory, keeping the terminal for the status line. Compose restart policies are honoured with
backoff: ``always`` / ``unless-stopped`` restart any exit, ``on-failure`` a non-zero one.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from seasnake.services.launcher.plan import ProcessSpec, local_env

log = logging.getLogger("seasnake.launcher")

PR_SET_PDEATHSIG = 1
MAX_RESTARTS = 5


_prctl = ctypes.CDLL(None, use_errno=True).prctl  # resolved here, not in the forked child


def die_with_parent() -> None:
    """Runs in the child between fork and exec (so it only calls the pre-resolved function):
    SIGTERM when the launcher goes away. The setting survives the exec."""
    _prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


@dataclass
class Managed:
    spec: ProcessSpec
    log_path: Path
    process: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    restart_at: float | None = None
    exit_codes: list[int] = field(default_factory=list)
    _log: IO[bytes] | None = None

    @property
    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None


class Supervisor:
    """The session's processes."""

    def __init__(self, log_dir: Path, cwd: Path | None = None) -> None:
        self.log_dir = log_dir
        self.cwd = cwd
        self.managed: dict[str, Managed] = {}
        self.stopping = False

    def start(self, spec: ProcessSpec) -> Managed:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        managed = self.managed.get(spec.name) or Managed(spec, self.log_dir / f"{spec.name}.log")
        self.managed[spec.name] = managed
        self._spawn(managed)
        return managed

    def _spawn(self, managed: Managed) -> None:
        if managed._log is None:
            managed._log = managed.log_path.open("ab")
        managed.process = subprocess.Popen(
            managed.spec.argv,
            env=local_env(managed.spec),
            cwd=self.cwd,
            stdin=subprocess.DEVNULL,
            stdout=managed._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=die_with_parent,
        )
        managed.restart_at = None
        log.info("started %s (pid %d)", managed.spec.name, managed.process.pid)

    def poll(self) -> list[str]:
        """Notice exits and apply restart policies; return what happened (for the terminal)."""
        events = []
        now = time.monotonic()
        for managed in self.managed.values():
            process = managed.process
            if process is not None and process.poll() is not None and managed.restart_at is None:
                code = process.returncode
                managed.exit_codes.append(code)
                managed.process = None
                policy = managed.spec.restart
                again = policy in ("always", "unless-stopped") or (
                    policy.startswith("on-failure") and code != 0
                )
                if again and not self.stopping and managed.restarts < MAX_RESTARTS:
                    managed.restart_at = now + min(2.0**managed.restarts, 10.0)
                    events.append(f"{managed.spec.name} exited ({code}), restarting")
                else:
                    events.append(f"{managed.spec.name} exited ({code})")
            if managed.restart_at is not None and now >= managed.restart_at and not self.stopping:
                managed.restarts += 1
                self._spawn(managed)
        return events

    def running(self, service: str | None = None) -> list[Managed]:
        return [
            m for m in self.managed.values()
            if m.running and (service is None or m.spec.service == service)
        ]  # fmt: skip

    def stop_all(self, timeout: float = 20.0) -> dict[str, int | None]:
        """SIGTERM in stop order (actors, learner, replay), SIGKILL what outlives ``timeout``."""
        self.stopping = True
        codes: dict[str, int | None] = {}
        by_order: dict[int, list[Managed]] = {}
        for managed in self.managed.values():
            by_order.setdefault(managed.spec.stop_order, []).append(managed)
        for order in sorted(by_order):
            group = by_order[order]
            for managed in group:
                if managed.running:
                    assert managed.process is not None
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(managed.process.pid, signal.SIGTERM)
            end = time.monotonic() + timeout
            for managed in group:
                codes[managed.spec.name] = self._reap(managed, end)
        for managed in self.managed.values():
            if managed._log is not None:
                managed._log.close()
                managed._log = None
        return codes

    def _reap(self, managed: Managed, end: float) -> int | None:
        process = managed.process
        if process is None:
            return managed.exit_codes[-1] if managed.exit_codes else None
        try:
            code = process.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop in time, killing it", managed.spec.name)
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            code = process.wait(timeout=10)
        # anything its children left behind in the group goes too
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(process.pid, signal.SIGKILL)
        managed.exit_codes.append(code)
        managed.process = None
        return code

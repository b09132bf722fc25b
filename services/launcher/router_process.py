"""The session's router as a supervised process of its own (issue 25).

``seasnake up`` used to hold the Zenoh router in the launcher process, so a kill -9 of it ended
the session. Now the launcher runs it as a child (``router_child.py``: the deployment router's
configuration, TLS, mutual authentication, the ACL, with few imports) and a watcher thread
restarts it on the same endpoint whenever it exits while the session runs; the services are
Zenoh clients and reconnect on their own (``tests/test_faults.py`` covers a router restart).
The child gets SIGTERM if the launcher dies (``PR_SET_PDEATHSIG``), like every other process of
the session.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

from seasnake.common.bus_settings import RouterSettings
from seasnake.common.settings import env_var
from seasnake.services.launcher.supervisor import die_with_parent

log = logging.getLogger("seasnake.launcher")

BACKOFF_MAX_S = 5.0


class RouterStartError(RuntimeError):
    """The router could not listen (the endpoint is taken or invalid)."""


def _host_port(endpoint: str) -> tuple[str, int] | None:
    try:
        address = endpoint.split("/", 1)[1].split("#", 1)[0]
        host, port = address.rsplit(":", 1)
        return host.strip("[]"), int(port)
    except (IndexError, ValueError):
        return None


def _accepts(address: tuple[str, int]) -> bool:
    with socket.socket(socket.AF_INET6 if ":" in address[0] else socket.AF_INET) as sock:
        sock.settimeout(0.2)
        return sock.connect_ex(address) == 0


class SupervisedRouter:
    """The router on ``listen`` in a child process, restarted when it exits."""

    def __init__(
        self,
        listen: str,
        credentials: Path | None,
        log_path: Path,
        echo: Callable[[str], None] = print,
        *,
        max_gradient_rate: float | None = None,
    ) -> None:
        self.listen = listen
        self.address = _host_port(listen)
        self.argv = [sys.executable, "-m", "seasnake.services.launcher.router_child", listen,
                     *([] if credentials is None else [str(credentials)])]  # fmt: skip
        # the child reads RouterSettings from the environment (this process's, unless given)
        self.env = None
        if max_gradient_rate is not None:
            rate_env = env_var(RouterSettings, "max_gradient_rate")
            self.env = {**os.environ, rate_env: str(max_gradient_rate)}
        self.log_path = log_path
        self.echo = echo
        self.restarts = 0
        self.exit_codes: list[int] = []
        self.process: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None
        self._stopping = threading.Event()
        self._watcher: threading.Thread | None = None

    def start(self, timeout_s: float = 60.0) -> None:
        """Start the router and wait until it accepts connections; :class:`RouterStartError`
        when the endpoint is already served or the router exits first."""
        if self.address is not None and _accepts(self.address):
            raise RouterStartError(f"something already listens on {self.listen}")
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = self.log_path.open("ab")
        self._spawn()
        end = time.monotonic() + timeout_s
        while not self._listening():
            assert self.process is not None
            if self.process.poll() is not None:
                raise RouterStartError(self._tail())
            if time.monotonic() > end:
                self.close()
                raise RouterStartError(f"the router did not listen within {timeout_s:.0f} s")
            time.sleep(0.05)
        self._watcher = threading.Thread(target=self._watch, name="router-watch", daemon=True)
        self._watcher.start()

    def _listening(self) -> bool:
        if self.address is None:  # an endpoint we cannot dial ourselves: the log says it
            return b"listening on" in self.log_path.read_bytes()
        return _accepts(self.address)

    def _spawn(self) -> None:
        self.process = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=die_with_parent,
            env=self.env,
        )
        log.info("started router (pid %d)", self.process.pid)

    def _watch(self) -> None:
        while not self._stopping.is_set():
            process = self.process
            assert process is not None
            code = process.wait()
            if self._stopping.is_set():
                return
            self.exit_codes.append(code)
            delay = min(0.5 * 2**self.restarts, BACKOFF_MAX_S)
            self.echo(f"router exited ({code}), restarting in {delay:.1f} s")
            if self._stopping.wait(delay):
                return
            self.restarts += 1
            self._spawn()

    def _tail(self) -> str:
        with contextlib.suppress(OSError):
            lines = self.log_path.read_text(errors="replace").strip().splitlines()
            return "; ".join(lines[-3:]) or "the router exited"
        return "the router exited"

    def close(self, timeout_s: float = 10.0) -> int | None:
        """SIGTERM the router (SIGKILL after ``timeout_s``); its exit code."""
        self._stopping.set()
        process = self.process
        code = None
        if process is not None:
            if process.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    process.send_signal(signal.SIGTERM)
                try:
                    code = process.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    process.kill()
                    code = process.wait()
            else:
                code = process.returncode
        if self._watcher is not None:
            self._watcher.join(timeout=timeout_s)
        if self._log is not None:
            self._log.close()
            self._log = None
        return code

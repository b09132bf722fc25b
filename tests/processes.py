"""The one harness for real service processes, shared by ``tests/`` and ``bench/``: a free port,
an in-process Zenoh router, a service process in its own process group, waiting on its status.

It lives with the tests, not in the installed package: it is test equipment, and a user's
``pip install seasnake`` should not ship it. The benchmarks import it from here (``bench/``
puts ``tests/`` on ``sys.path``), so neither folder keeps a copy.

- :func:`free_port` / :func:`router`: a loopback endpoint nobody uses, and a router on it;
- :func:`start` / :func:`stop`: a ``python ...`` process with captured output, stopped by
  signal (killed if it does not stop);
- :func:`service`: both around a block, failing the test when the process crashed, i.e. did
  not exit with ``expect_exit`` (0: a clean stop on SIGTERM);
- :func:`wait_until` / :func:`wait_status`: poll a condition with a deadline; a status query
  that got no answer (``None``) is retried, not an error.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

from seasnake.common.bus import free_endpoint, free_port  # noqa: F401 - the harness's too

T = TypeVar("T")
REPO = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def router(endpoint: str | None = None) -> Iterator[str]:
    """A real Zenoh router in this process (on a free port by default); yields its endpoint."""
    from seasnake.common.bus import start_router

    endpoint = endpoint or free_endpoint()
    session = start_router([endpoint])
    try:
        yield endpoint
    finally:
        session.close()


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


def wait_status(
    query: Callable[[], dict[str, Any] | None],
    condition: Callable[[dict[str, Any]], bool],
    what: str,
    deadline_s: float = 30.0,
    interval_s: float = 0.1,
) -> dict[str, Any]:
    """Poll a service's status (``query()``; ``None`` = no answer yet, retried) until
    ``condition(status)`` holds; return that status."""

    def check() -> dict[str, Any] | None:
        status = query()
        return status if status is not None and condition(status) else None

    return wait_until(check, deadline_s, interval_s, what=what)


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
    except ValueError:  # already communicated: the output was read before
        out = b""
    return (out or b"").decode(errors="replace") if isinstance(out, bytes) else (out or "")


class ServiceCrashed(AssertionError):
    """A service process ended with another exit status than the one expected."""


@contextlib.contextmanager
def service(
    args: Sequence[str],
    env: dict[str, str] | None = None,
    *,
    expect_exit: int = 0,
    stop_timeout: float = 30.0,
    **kw: Any,
) -> Iterator[subprocess.Popen]:
    """Run a service process around a block, then stop it (SIGTERM). The process's output is
    left in ``proc.output``. When the block succeeded but the process did not end with
    ``expect_exit`` (a crash, at any time, shutdown included), :class:`ServiceCrashed` fails
    the test with the output; when the block failed, the output is printed beside its error."""
    proc = start(args, env=env, **kw)
    failed = False
    try:
        yield proc
    except BaseException:
        failed = True
        raise
    finally:
        proc.output = stop(proc, timeout=stop_timeout)  # type: ignore[attr-defined]
        if failed:
            print(proc.output)  # type: ignore[attr-defined]
        elif proc.returncode != expect_exit:
            raise ServiceCrashed(
                f"{' '.join(args)} exited with {proc.returncode}, expected {expect_exit}:\n"
                f"{proc.output[-4000:]}"  # type: ignore[attr-defined]
            )


def session_processes(sid: int) -> list[int]:
    """Pids of the live processes of session ``sid`` (a command started with
    ``start_new_session=True``: everything it left running; zombies are dead)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # gone meanwhile
        if int(fields[3]) == sid and fields[0] != "Z":  # stat fields 3 (state) and 6 (session)
            pids.append(int(entry.name))
    return pids


@contextlib.contextmanager
def session_killed_after(command: subprocess.Popen) -> Iterator[None]:
    """Whatever of ``command``'s session (``start_new_session=True``) is alive when the block
    ends, passed or failed, is killed: a failing test leaves no experiment running."""
    try:
        yield
    finally:
        if command.poll() is None or session_processes(command.pid):
            os.killpg(command.pid, signal.SIGKILL)
            command.wait()


def sigterm_expect_130(command: subprocess.Popen, log: Path, timeout: float) -> None:
    """SIGTERM an experiment command: it must exit 130 (the Ctrl-C path) within ``timeout``
    and leave no process of its session behind."""
    command.send_signal(signal.SIGTERM)
    assert command.wait(timeout=timeout) == 130, log.read_text()
    wait_until(lambda: not session_processes(command.pid), 60, 0.2, "no process left")

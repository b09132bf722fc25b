"""A worker loop that raises is restarted and counted; one that returns ends; stop ends it."""

from __future__ import annotations

import threading

from processes import wait_until

from seasnake.common.worker_threads import RestartingThread


def test_a_dying_loop_is_restarted_and_counted() -> None:
    stop = threading.Event()
    runs: list[int] = []

    def loop() -> None:
        runs.append(1)
        if len(runs) <= 3:
            raise PermissionError("/proc/1/cwd")
        stop.wait()

    thread = RestartingThread("test-worker", loop, stop, backoff_s=0.01)
    thread.start()
    wait_until(lambda: len(runs) == 4, 10, what="three restarts")
    assert thread.is_alive()
    assert thread.status() == {
        "alive": True,
        "restarts": 3,
        "last_error": "PermissionError: /proc/1/cwd",
    }
    stop.set()
    thread.join(5)
    assert not thread.is_alive() and thread.restarts == 3


def test_stop_during_the_backoff_ends_the_thread() -> None:
    stop = threading.Event()

    def loop() -> None:
        raise RuntimeError("always")

    thread = RestartingThread("test-worker", loop, stop, backoff_s=60.0)
    thread.start()
    wait_until(lambda: thread.restarts == 1, 10, what="the first death")
    stop.set()
    thread.join(5)
    assert not thread.is_alive() and thread.restarts == 1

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


def test_a_byte_bounded_queue_refuses_past_its_bytes_and_frees_them_on_get() -> None:
    import queue

    import pytest

    from seasnake.common.bounded_queue import ByteBoundedQueue

    work = ByteBoundedQueue(maxsize=100, max_bytes=10)
    work.put_nowait(b"123456")
    with pytest.raises(queue.Full):
        work.put_nowait(b"12345")  # 11 bytes
    work.put_nowait(b"1234")
    assert work.nbytes == 10 and work.qsize() == 2
    assert work.get_nowait() == b"123456" and work.nbytes == 4
    work.get(timeout=1)
    work.put_nowait(b"x" * 50)  # an empty queue takes one oversized item
    assert work.nbytes == 50

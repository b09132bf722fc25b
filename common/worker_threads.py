"""Worker threads that a bug cannot silently kill.

A service's worker loop (replay's writer and ingest threads, the learner's apply loop) handles
every input error itself as a counted rejection; what escapes anyway is a bug. Before, such an
exception ended the thread and every later request on its queue timed out (issue 11: a
``PermissionError`` killed ``replay-ingest``). :class:`RestartingThread` logs the traceback,
counts a restart and runs the loop again after a short backoff, until the service stops.
"""

from __future__ import annotations

import logging
import threading
import traceback
from collections.abc import Callable

log = logging.getLogger("seasnake.worker_threads")


class RestartingThread:
    """Run ``loop()`` in a daemon thread; restart it (counted) whenever it raises.

    ``loop`` returns normally when ``stop`` is set; raising means it died.
    """

    def __init__(
        self,
        name: str,
        loop: Callable[[], None],
        stop: threading.Event,
        *,
        backoff_s: float = 0.05,
        max_backoff_s: float = 2.0,
    ) -> None:
        self.name = name
        self._loop = loop
        self._stop = stop
        self._backoff_s = backoff_s
        self._max_backoff_s = max_backoff_s
        self.restarts = 0
        self.last_error: str | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def _run(self) -> None:
        backoff = self._backoff_s
        while True:
            try:
                self._loop()
                return
            except Exception as exc:  # a bug: logged with its traceback, counted, restarted
                self.restarts += 1
                self.last_error = f"{type(exc).__name__}: {exc}"[:300]
                log.error(
                    "thread %s died (restart %d): %s",
                    self.name,
                    self.restarts,
                    "".join(traceback.format_exception(exc)).rstrip(),
                )
            if self._stop.wait(backoff):
                return
            backoff = min(backoff * 2, self._max_backoff_s)

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def is_alive(self) -> bool:
        return self._thread.is_alive()

    def status(self) -> dict[str, object]:
        return {"alive": self.is_alive(), "restarts": self.restarts, "last_error": self.last_error}

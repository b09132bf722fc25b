"""One way to spread independent simulation jobs over worker processes.

The simulation stages (trial generation, evaluation, calibration) all map a pure function over
seeded jobs. Here is the one place that chooses the start method (``forkserver`` where the OS
has it: no fork of a process that holds Zenoh or torch threads), keeps each worker to one BLAS
thread (the machine's cores are shared), and runs small jobs inline. Leaving the ``with`` of a
pool (an error, Ctrl-C, or SIGTERM under :func:`~seasnake.common.interrupts.sigterm_as_interrupt`)
terminates the workers: none outlives the command.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any


def _worker_init() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _context() -> Any:
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def pool_imap(
    function: Callable[[Any], Any], jobs: Iterable[Any], workers: int, *, ordered: bool = True
) -> Iterator[Any]:
    """``function(job)`` for every job, in ``workers`` processes (inline when 1 or one job).

    Results come in job order, or as they finish with ``ordered=False``. ``function`` must be
    importable (module level) and its jobs and results picklable."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    jobs = list(jobs)
    if workers == 1 or len(jobs) <= 1:
        yield from map(function, jobs)
        return
    with _context().Pool(min(workers, len(jobs)), initializer=_worker_init) as pool:
        mapper = pool.imap if ordered else pool.imap_unordered
        yield from mapper(function, jobs, chunksize=1)


def pool_map(function: Callable[[Any], Any], jobs: Iterable[Any], workers: int) -> list[Any]:
    """:func:`pool_imap` collected into a list, in job order."""
    return list(pool_imap(function, jobs, workers))


@contextmanager
def worker_pool(workers: int) -> Iterator[Any]:
    """A pool of ``workers`` processes kept for many rounds of jobs (a training loop's
    rollouts: starting workers costs seconds of imports each time), terminated on leaving."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    with _context().Pool(workers, initializer=_worker_init) as pool:
        yield pool

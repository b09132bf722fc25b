"""A bounded CPU burner: ``--procs`` processes that spin for ``--seconds`` and then exit.

Used to show that a test's outcome does not depend on a quiet machine, e.g. the staleness proof
of ``docs/protocol.md`` (4 burners = the 2 cores oversubscribed 2x)::

    nice -n 10 .venv/bin/python bench/cpu_burner.py --procs 4 --seconds 900 &
    nice -n 10 .venv/bin/python -m pytest tests/test_actor_offline.py -k learn_from_trials
"""

from __future__ import annotations

import argparse
import multiprocessing
import time


def spin(seconds: float) -> None:
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:
        for _ in range(10_000):
            x = (x * 1103515245 + 12345) & 0x7FFFFFFF


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--procs", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=600.0)
    args = parser.parse_args()
    procs = [multiprocessing.Process(target=spin, args=(args.seconds,)) for _ in range(args.procs)]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join()


if __name__ == "__main__":
    main()

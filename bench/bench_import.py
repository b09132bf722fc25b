"""Benchmark of the hardware trial import: throughput (control steps/s) and database size.

Baseline, measured in the same run on the same files: just unpickling the raw ``.snake`` bytes
(with the restricted unpickler, which is the least any reader of these files must do). Then the
full import (unpickle, validate, re-run the controller, build the trial), the MCAP write, and
reading the database back. The controller's own share is timed alone (``window_states`` +
``step`` on the logged torques of every compliant trial, what the import re-runs).
Sizes: the MCAP database against the raw ``.snake`` files.

Usage::

    .venv/bin/python bench/bench_import.py [--data ../shared/data/hardware-trials] [--repeat 5]

(the default data folder is ``$SEASNAKE_SHARED/data/hardware-trials``, as in the tests).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import time
from collections.abc import Callable
from pathlib import Path

from seasnake.common.hardware_import import find_snake_files, import_snake_file
from seasnake.common.legacy_log import load_restricted
from seasnake.common.shape_control import ShapeController
from seasnake.common.trial_db import read_trials, write_trials

SHARED = Path(os.environ.get("SEASNAKE_SHARED", Path(__file__).resolve().parents[2] / "shared"))
DEFAULT_DATA = SHARED / "data" / "hardware-trials"


def _best_of(repeat: int, work: Callable[[], object]) -> float:
    """Least CPU seconds of this process over ``repeat`` runs (the machine is shared, so
    wall time mostly measures the other tenants)."""
    times = []
    for _ in range(repeat):
        start = time.process_time()
        work()
        times.append(time.process_time() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()

    files = find_snake_files([args.data])
    blobs = [path.read_bytes() for path in files]
    trials = [import_snake_file(path) for path in files]
    steps = sum(t.steps for t in trials)
    raw_bytes = sum(len(b) for b in blobs)

    def unpickle() -> None:
        for path, blob in zip(files, blobs, strict=True):
            load_restricted(blob, path)

    def full_import() -> None:
        for path in files:
            import_snake_file(path)

    def write() -> bytes:
        buffer = io.BytesIO()
        write_trials(buffer, trials)
        return buffer.getvalue()

    database = write()

    def read() -> None:
        for _ in read_trials(database):
            pass

    compliant = [t for t in trials if t.controller == "compliant"]
    controller_steps = sum(t.steps for t in compliant)

    def controller() -> None:
        for trial in compliant:
            ctrl = ShapeController(trial.params, mode="compliant")
            for tau in trial.tau_ext:
                ctrl.window_states(tau)
                ctrl.step(tau)

    seconds = {
        "unpickle (baseline)": _best_of(args.repeat, unpickle),
        "import (read + verify)": _best_of(args.repeat, full_import),
        "write MCAP": _best_of(args.repeat, write),
        "read MCAP": _best_of(args.repeat, read),
    }
    controller_s = _best_of(args.repeat, controller)
    baseline = seconds["unpickle (baseline)"]
    print(f"{len(files)} files, {steps} control steps, best of {args.repeat} (CPU seconds)")
    print("| stage | CPU seconds | steps/s | time vs baseline |")
    print("|---|---|---|---|")
    for stage, value in seconds.items():
        print(f"| {stage} | {value:.3f} | {steps / value:,.0f} | {value / baseline:.2f}x |")
    print(
        f"controller alone (window_states + step, {len(compliant)} compliant trials, "
        f"{controller_steps} steps): {controller_s:.3f} CPU s, "
        f"{1e6 * controller_s / controller_steps:.1f} us per step"
    )
    print()
    print("| data | bytes | vs raw .snake |")
    print("|---|---|---|")
    print(f"| raw .snake files | {raw_bytes:,} | 1.00 |")
    print(f"| MCAP database (zstd chunks) | {len(database):,} | {len(database) / raw_bytes:.2f} |")
    per_step = len(database) / steps
    summary = {
        "files": len(files),
        "steps": steps,
        "seconds": seconds,
        "controller_us_per_step": 1e6 * controller_s / controller_steps,
        "raw_bytes": raw_bytes,
        "mcap_bytes": len(database),
        "mcap_bytes_per_step": per_step,
    }
    print()
    print(json.dumps(summary))


if __name__ == "__main__":
    main()

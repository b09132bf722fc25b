"""Replay under a flood: valid acknowledged inserts as fast as the server takes them, for 60 s,
while the server's resident memory (RSS, ``/proc/PID/status``) is sampled 4 times a second.

    nice -n 10 .venv/bin/python bench/bench_flood.py [--seconds 60] [--table-bytes 67108864]

The memory budget is the server's own idle RSS, measured in the same run before the flood,
plus its configured byte capacity (``SEASNAKE_REPLAY_TABLE_BYTES``); the bench reports the peak
RSS against that budget, and fails (exit 1) when the peak exceeds budget plus ``--margin-mib``
(64 MiB: what the server allocates on first use beyond its idle state and the stored data,
i.e. Zenoh's and the segment writer's buffers, the modules loaded by the first insert and the
allocator's slack; measured as the intercept over capacities of 16, 64 and 128 MiB). The
transitions are large (1,024 floats per observation) so that the data, not the bookkeeping,
dominates.

Runs its own Zenoh router on a free loopback port and a real ``python -m seasnake.services.replay``
process; prints a Markdown table (the one in docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

from seasnake.common.bus import free_port, open_session, query_json, start_router  # noqa: E402
from seasnake.common.bus_settings import BusSettings  # noqa: E402
from seasnake.common.keys import Keys  # noqa: E402
from seasnake.services.replay.client import ReplayClient  # noqa: E402


def rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS")


def batch(rows: int, obs: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.standard_normal((rows, obs)).astype(np.float32),
        "action": rng.integers(0, 2, rows).astype(np.int64),
        "reward": rng.standard_normal(rows).astype(np.float32),
        "next_obs": rng.standard_normal((rows, obs)).astype(np.float32),
        "terminated": np.zeros(rows, bool),
        "truncated": np.zeros(rows, bool),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--table-bytes", type=int, default=64 * 1024 * 1024)
    parser.add_argument("--rows", type=int, default=64, help="transitions per insert")
    parser.add_argument("--obs", type=int, default=1024, help="floats per observation")
    parser.add_argument("--writers", type=int, default=2, help="inserting threads")
    parser.add_argument(
        "--margin-mib", type=float, default=64.0, help="allowed above idle RSS + capacity"
    )
    args = parser.parse_args()

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    namespace = f"flood{os.getpid()}"
    data = Path(tempfile.mkdtemp(prefix="secr-flood-"))
    env = {
        **os.environ,
        "SEASNAKE_ZENOH_CONNECT": endpoint,
        "SEASNAKE_NAMESPACE": namespace,
        "SEASNAKE_REPLAY_TABLE_BYTES": str(args.table_bytes),
    }
    router = start_router([endpoint])
    server = subprocess.Popen(
        [sys.executable, "-m", "seasnake.services.replay", "--data-dir", str(data / "replay")],
        cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    session = open_session(BusSettings(zenoh_connect=[endpoint], namespace=namespace))
    keys = Keys(namespace)
    try:
        deadline = time.monotonic() + 60
        while query_json(session, keys.replay_status, 1.0) is None:
            if time.monotonic() > deadline or server.poll() is not None:
                raise SystemExit("replay did not start")
        time.sleep(2.0)
        idle = rss_bytes(server.pid)
        samples: list[int] = []
        stop = threading.Event()
        inserted = [0] * args.writers
        refused = [0] * args.writers

        def sample() -> None:
            while not stop.wait(0.25):
                samples.append(rss_bytes(server.pid))

        def write(index: int) -> None:
            client = ReplayClient(session, keys, timeout=30.0)
            payload = batch(args.rows, args.obs, index)
            seq = 0
            while not stop.is_set():
                ack = client.insert(payload, actor_id=f"flood{index}", seq=seq, env_id="flood")
                if ack.status == "stored":
                    inserted[index] += 1
                else:
                    refused[index] += 1
                seq += 1

        threads = [threading.Thread(target=sample)]
        threads += [threading.Thread(target=write, args=(i,)) for i in range(args.writers)]
        began = time.monotonic()
        for thread in threads:
            thread.start()
        time.sleep(args.seconds)
        stop.set()
        for thread in threads:
            thread.join(timeout=60)
        took = time.monotonic() - began
        status = query_json(session, keys.replay_status, 10.0) or {}
        alive = server.poll() is None
    finally:
        session.close()
        server.terminate()
        server.wait(timeout=60)
        router.close()
        shutil.rmtree(data, ignore_errors=True)

    row_bytes = 2 * args.obs * 4 + 8 + 4 + 2
    sent = sum(inserted) * args.rows * row_bytes
    peak = max(samples) if samples else 0
    budget = idle + args.table_bytes
    limit = budget + args.margin_mib * 1024 * 1024
    mib = 1024 * 1024
    print(f"replay flood: {args.seconds:.0f} s, {args.writers} writers, {args.rows} x {args.obs}")
    timeline = " ".join(f"{samples[i] / mib:.0f}" for i in range(0, len(samples), 40))
    print(f"RSS every 10 s (MiB): {timeline}")
    held = f"{status.get('transitions')} (evicted {status.get('evicted')})"
    above = (peak - idle) / args.table_bytes
    rows = [
        ("inserts stored / refused", f"{sum(inserted)} / {sum(refused)}"),
        (
            "transition data sent",
            f"{sent / mib:.0f} MiB ({sent / args.table_bytes:.1f} x capacity)",
        ),
        ("insert rate", f"{sum(inserted) * args.rows / took:.0f} transitions/s"),
        ("transitions held at the end", held),
        ("idle RSS (baseline)", f"{idle / mib:.0f} MiB"),
        ("byte capacity (SEASNAKE_REPLAY_TABLE_BYTES)", f"{args.table_bytes / mib:.0f} MiB"),
        ("budget = idle + capacity", f"{budget / mib:.0f} MiB"),
        ("peak RSS", f"{peak / mib:.0f} MiB ({above:.2f} x capacity above idle)"),
        ("final RSS", f"{(samples[-1] if samples else 0) / mib:.0f} MiB"),
        (f"limit = budget + {args.margin_mib:.0f} MiB", f"{limit / mib:.0f} MiB"),
        ("server alive after the flood", str(alive)),
    ]
    print("| figure | value |")
    print("|---|---|")
    for name, value in rows:
        print(f"| {name} | {value} |")
    ok = alive and peak <= limit
    print("PASS" if ok else "FAIL: peak RSS over the limit or the server died")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

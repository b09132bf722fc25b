"""Replay benchmark: insert rates, episode sample latency and recovery time, each against the raw
``mcap`` writer / reader on the same data, measured in the same run.

    .venv/bin/python bench/bench_replay.py [--batches 400] [--episodes 1000] [--recovery 1000000]

Runs its own Zenoh router on a free loopback port and a real ``python -m seasnake.services.replay``
process (the shared harness of ``tests/processes.py``), reaches it only through
``ReplayClient``; prints a Markdown table (the one in docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # the one process harness, shared with the tests

import processes  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap.writer import CompressionType, Writer  # noqa: E402

from seasnake.common.bus import open_session  # noqa: E402
from seasnake.common.bus_settings import BusSettings  # noqa: E402
from seasnake.common.codec import encode  # noqa: E402
from seasnake.common.keys import Keys  # noqa: E402
from seasnake.common.messages.replay import EpisodeRequest, TransitionBatch  # noqa: E402
from seasnake.services.replay.client import ReplayClient  # noqa: E402
from seasnake.services.replay.rate_limiter import MinSize  # noqa: E402
from seasnake.services.replay.records import (  # noqa: E402
    SCHEMA_BYTES,
    SCHEMA_NAME,
    TOPIC,
    TransitionBlock,
    encode_record,
)
from seasnake.services.replay.recovery import recover  # noqa: E402
from seasnake.services.replay.seen_keys import SeenKeys  # noqa: E402
from seasnake.services.replay.signature import Signature  # noqa: E402
from seasnake.services.replay.storage import SEGMENT_DIR, SegmentWriter  # noqa: E402
from seasnake.services.replay.tables import Table  # noqa: E402

BATCH = 256
OBS = 7
HARDWARE = (
    Path(os.environ.get("SEASNAKE_SHARED", REPO.parent / "shared")) / "data" / "hardware-trials"
)


def arrays(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.standard_normal((BATCH, OBS)).astype(np.float32),
        "action": rng.integers(0, 9, BATCH).astype(np.int64),
        "reward": rng.standard_normal(BATCH).astype(np.float32),
        "next_obs": rng.standard_normal((BATCH, OBS)).astype(np.float32),
        "terminated": np.zeros(BATCH, dtype=bool),
        "truncated": np.zeros(BATCH, dtype=bool),
    }


def raw_write(path: Path, blocks: list[TransitionBlock], fsync_each: bool) -> float:
    """Seconds for the plain mcap Writer to store the same records (optionally fsync each)."""
    started = time.perf_counter()
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start()
        schema = writer.register_schema(SCHEMA_NAME, "jsonschema", SCHEMA_BYTES)
        channel = writer.register_channel(TOPIC, "json", schema)
        for block in blocks:
            now = time.time_ns()
            writer.add_message(channel, now, encode_record(block), now)
            if fsync_each:
                writer.flush()
                os.fsync(stream.fileno())
        writer.finish()
        stream.flush()
        os.fsync(stream.fileno())
    return time.perf_counter() - started


def acked_rate(replay: ReplayClient, frames: list[bytes], window: int) -> float:
    """Transitions/s of acknowledged inserts with ``window`` queries in flight."""
    started = time.perf_counter()
    acks = replay.insert_many(frames, in_flight=window, timeout=30.0)
    elapsed = time.perf_counter() - started
    assert all(ack.status == "stored" for ack in acks), [a for a in acks if a.status != "stored"]
    return len(frames) * BATCH / elapsed


def stream_rate(replay: ReplayClient, frames: list[bytes]) -> tuple:
    """Transitions/s of fire-and-forget puts (the client's stream publisher, as actors use it,
    with the frames encoded beforehand) until the server has stored them, and the loss."""
    before = replay.status()["transitions_stored"]
    stream = replay.transition_stream("stream", "env", "bench", max_pending=len(frames))
    assert stream.wait_subscribed(30), "the replay server does not subscribe to the stream"
    publisher = stream.publisher
    started = time.perf_counter()
    for frame in frames:
        publisher.put(frame, items=BATCH)
    target = before + len(frames) * BATCH
    stored, last_change, last = before, time.monotonic(), before
    while stored < target and time.monotonic() - last_change < 3.0:
        time.sleep(0.01)
        stored = replay.status()["transitions_stored"]
        if stored != last:
            last, last_change = stored, time.monotonic()
    elapsed = time.perf_counter() - started
    stream.close()
    return (stored - before) / elapsed, 1 - (stored - before) / (len(frames) * BATCH)


def percentile_ms(samples: list[float], q: float) -> float:
    return float(np.percentile(np.array(samples) * 1e3, q))


def episode_latency(replay: ReplayClient, count: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    uniform, named, seen = [], [], []
    for _ in range(count):
        started = time.perf_counter()
        header, _ = replay.sample_episodes(EpisodeRequest(count=1, window=int(rng.integers(6))))
        uniform.append(time.perf_counter() - started)
        assert header.error == "", header.error
        seen.append((header.trials[0], header.windows[0], header.starts[0]))
    for k in range(count // 4):
        trial, window, start = seen[k]
        request = EpisodeRequest(trial=trial, window=window, start=start)
        started = time.perf_counter()
        header, _ = replay.sample_episodes(request)
        named.append(time.perf_counter() - started)
        assert header.error == "", header.error
    floor = []
    for _ in range(count):
        started = time.perf_counter()
        replay.status()
        floor.append(time.perf_counter() - started)
    batch = []
    for _ in range(count // 10):
        started = time.perf_counter()
        replay.sample_episodes(EpisodeRequest(count=32, window=int(rng.integers(6))))
        batch.append(time.perf_counter() - started)
    return {
        "uniform_p50": percentile_ms(uniform, 50),
        "uniform_p99": percentile_ms(uniform, 99),
        "named_p50": percentile_ms(named, 50),
        "named_p99": percentile_ms(named, 99),
        "floor_p50": percentile_ms(floor, 50),
        "floor_p99": percentile_ms(floor, 99),
        "batch32_p50": percentile_ms(batch, 50),
        "batch32_p99": percentile_ms(batch, 99),
    }


def local_episode_baseline(trials_db: Path, count: int) -> dict[str, float]:
    """The no-server alternative: the raw reader loads the database, then the cutter cuts."""
    from seasnake.common.trial_db import read_trials
    from seasnake.common.window_mdp import cut_episode, valid_starts

    started = time.perf_counter()
    trials = list(read_trials(trials_db))
    load_s = time.perf_counter() - started
    rng = np.random.default_rng(0)
    cuts = []
    for _ in range(count):
        trial = trials[int(rng.integers(len(trials)))]
        starts = valid_starts(trial)
        began = time.perf_counter()
        cut_episode(trial, int(rng.integers(6)), int(starts[int(rng.integers(len(starts)))]))
        cuts.append(time.perf_counter() - began)
    return {
        "load_s": load_s,
        "cut_p50": percentile_ms(cuts, 50),
        "cut_p99": percentile_ms(cuts, 99),
    }


def recovery_bench(directory: Path, transitions: int) -> dict[str, float]:
    """Recovery of ``transitions`` (footerless and complete) vs a raw mcap read of the files."""
    batches = transitions // BATCH
    template = arrays(1)
    writer = SegmentWriter(directory / SEGMENT_DIR, segment_bytes=1 << 62)
    for seq in range(batches):
        writer.write([TransitionBlock("bench", "env", "bench", seq, template)])
        if seq % 16 == 15:
            writer.commit(fsync=False)
    writer.commit(fsync=True)
    started = time.perf_counter()
    torn = recover(directory)  # footerless: scanned, then rewritten complete
    torn_s = time.perf_counter() - started
    assert sum(b.count for b in torn.blocks) == batches * BATCH
    started = time.perf_counter()
    complete = recover(directory)
    complete_s = time.perf_counter() - started
    assert not complete.truncated and len(complete.blocks) == batches
    started = time.perf_counter()
    table = Table.transitions(
        "bench", Signature.from_arrays(template), max_size=transitions, max_bytes=1 << 40,
        rate_limiter=MinSize(1),
    )  # fmt: skip
    seen = SeenKeys()
    for block in complete.blocks:  # what the server does next with the recovered batches
        table.check(block)
        seen.add(block.key)
        table.insert([block])
    index_s = time.perf_counter() - started
    started = time.perf_counter()
    count = 0
    for path in sorted((directory / SEGMENT_DIR).glob("*.mcap")):
        with open(path, "rb") as stream:
            for _, _, message in make_reader(stream).iter_messages():
                json.loads(message.data)
                count += 1
    raw_s = time.perf_counter() - started
    assert count == batches
    return {
        "transitions": batches * BATCH,
        "torn_s": torn_s,
        "complete_s": complete_s,
        "index_s": index_s,
        "raw_s": raw_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, default=400, help="insert batches of 256")
    parser.add_argument("--episodes", type=int, default=1000, help="episode requests")
    parser.add_argument("--recovery", type=int, default=1_000_000, help="transitions to recover")
    args = parser.parse_args()
    began = time.perf_counter()

    work = Path(tempfile.mkdtemp(prefix="bench-replay-"))
    router = processes.router()
    endpoint = router.__enter__()
    namespace = f"bench{os.getpid()}"
    env = dict(os.environ, SEASNAKE_ZENOH_CONNECT=endpoint, SEASNAKE_NAMESPACE=namespace)
    bus = BusSettings(zenoh_connect=[endpoint], namespace=namespace)
    keys = Keys(namespace)
    results: dict[str, object] = {}
    server = None
    session = None
    try:
        blocks = [TransitionBlock("raw", "env", "bench", i, arrays(i)) for i in range(args.batches)]
        raw_s = raw_write(work / "raw.mcap", blocks, fsync_each=False)
        raw_fsync_s = raw_write(work / "raw-fsync.mcap", blocks, fsync_each=True)
        results["raw_write"] = args.batches * BATCH / raw_s
        results["raw_write_fsync_each"] = args.batches * BATCH / raw_fsync_s

        server = processes.start(
            ["-m", "seasnake.services.replay", "--data-dir", str(work / "data"),
             "--ingest", str(HARDWARE)], env=env,
        )  # fmt: skip
        session = open_session(bus)
        replay = ReplayClient(session, keys, timeout=30.0)
        processes.wait_status(
            replay.status, lambda s: s["trials"] >= 16, "the server with the hardware trials", 120
        )

        def frames(actor: str) -> list[bytes]:
            return [
                encode(TransitionBatch(actor_id=actor, seq=i, env_id="bench"), arrays(i))
                for i in range(args.batches)
            ]

        results["acked_1"] = acked_rate(replay, frames("acked-1"), window=1)
        results["acked_8"] = acked_rate(replay, frames("acked-8"), window=8)
        results["stream"], results["stream_loss"] = stream_rate(replay, frames("stream"))
        results["episodes"] = episode_latency(replay, args.episodes)
        status = replay.status()
        results["status_group"] = {k: status[k] for k in ("transitions", "files", "bytes")}

        from seasnake.common.hardware_import import import_snake_file
        from seasnake.common.trial_db import write_trials

        trials_db = work / "hardware.mcap"
        write_trials(trials_db, [import_snake_file(p) for p in sorted(HARDWARE.rglob("*.snake"))])
        results["episode_local"] = local_episode_baseline(trials_db, args.episodes)
        results["recovery"] = recovery_bench(work / "recovery", args.recovery)
    finally:
        if session is not None:
            session.close()
        if server is not None:
            output = processes.stop(server, timeout=30)
            if server.returncode != 0:
                print(f"replay server exited with {server.returncode}:\n{output[-3000:]}")
        router.__exit__(None, None, None)
        shutil.rmtree(work, ignore_errors=True)
    results["runtime_s"] = time.perf_counter() - began
    report(results, args)


def report(r: dict, args: argparse.Namespace) -> None:
    e, local, rec = r["episodes"], r["episode_local"], r["recovery"]
    rows = [
        ("acked insert, 1 in flight (tr/s)", r["acked_1"], r["raw_write_fsync_each"],
         "raw writer, flush+fsync per batch"),
        ("acked insert, 8 in flight (tr/s)", r["acked_8"], r["raw_write_fsync_each"],
         "raw writer, flush+fsync per batch"),
        ("acked insert, 8 in flight (tr/s)", r["acked_8"], r["raw_write"],
         "raw writer, one fsync at the end"),
        ("fire-and-forget (tr/s, stored)", r["stream"], r["raw_write"],
         "raw writer, one fsync at the end"),
        ("episode p50, 1 window (ms)", e["uniform_p50"], local["cut_p50"],
         "in-process cut_episode p50"),
        ("episode p99, 1 window (ms)", e["uniform_p99"], local["cut_p99"],
         "in-process cut_episode p99"),
        ("episode p99, named (ms)", e["named_p99"], local["cut_p99"],
         "in-process cut_episode p99"),
        ("episode p50, 1 window (ms)", e["uniform_p50"], e["floor_p50"],
         "status get round trip p50 (bus floor)"),
        ("episode p99, 1 window (ms)", e["uniform_p99"], e["floor_p99"],
         "status get round trip p99 (bus floor)"),
        ("32 episodes p50 / p99 (ms)", e["batch32_p50"], e["batch32_p99"], "p99 (not a ratio)"),
        (f"recovery of {rec['transitions']:,} tr, torn segment (s)", rec["torn_s"],
         rec["raw_s"], "raw make_reader + json.loads"),
        (f"recovery of {rec['transitions']:,} tr, complete (s)", rec["complete_s"],
         rec["raw_s"], "raw make_reader + json.loads"),
        ("  + rebuilding the index and seen-set (s)", rec["complete_s"] + rec["index_s"],
         rec["raw_s"], "raw make_reader + json.loads"),
    ]  # fmt: skip
    print("| measure | replay | baseline | ratio | baseline is |")
    print("|---|---|---|---|---|")
    for name, ours, base, what in rows:
        ratio = "-" if "not a ratio" in what else f"{ours / base:.2f}"
        print(f"| {name} | {ours:,.2f} | {base:,.2f} | {ratio} | {what} |")
    print(
        f"\nfire-and-forget loss: {r['stream_loss']:.1%}; raw reader load of the 16 hardware"
        f" trials: {local['load_s']:.2f} s; batches={args.batches}, episodes={args.episodes};"
        f" benchmark runtime {r['runtime_s']:.0f} s"
    )


if __name__ == "__main__":
    main()

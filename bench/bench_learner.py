"""Benchmark: gradient packets applied per second and publish->applied latency, over the bus.

The distributed figure runs a real learner process (``python -m seasnake.services.learner``) behind
a
Zenoh router embedded in this process; this process plays the actors (encodes and puts
``GradientPacket`` frames of the paper's window network) and one weights subscriber (as an
actor would be). The baseline is the same work done in-process in the same run: the same
``GradientApplier`` steps (decode + checks + fused Adam), with and without encoding the weights
frame the learner publishes after each update. The ratio is the price of distribution.

CPU: the learner process's user+system time over the burst (all threads, from /proc) per packet,
against ``time.process_time`` per packet in-process; robust to the machine being shared.

Throughput: a burst of ``--packets`` frames put as fast as the sender can (congestion control
BLOCK, so nothing is dropped in transit); packets/s = packets / (last applied - first sent).
Latency: a paced run at ``--rate`` packets/s; the learner measures ``applied time - sent_at``
per packet (same machine clock) and reports p50/p99 in its status.

    .venv/bin/python bench/bench_learner.py            # defaults: 10000 packets, 500/s paced
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
import zenoh

REPO = Path(__file__).resolve().parents[1]

from seasnake.common.bus import free_port, open_session, query_json, start_router  # noqa: E402
from seasnake.common.bus_settings import BusSettings  # noqa: E402
from seasnake.common.codec import decode, encode  # noqa: E402
from seasnake.common.keys import Keys  # noqa: E402
from seasnake.common.messages.learner import GradientPacket, WeightsMessage  # noqa: E402
from seasnake.common.model import window_policy_spec  # noqa: E402
from seasnake.services.learner.apply import GradientApplier  # noqa: E402

BIG = 10**12


def in_process(packets: int, publish: bool) -> tuple[float, float]:
    """Packets/s (wall) and CPU us per packet of decode + check + Adam (+ weights encode)."""
    spec = window_policy_spec()
    applier = GradientApplier(spec, max_staleness=BIG)
    grad = np.random.default_rng(0).standard_normal(applier.num_params).astype(np.float32) * 0.01
    frames = [
        encode(GradientPacket(actor_id="bench", seq=i, weights_version=0), {"grad": grad})
        for i in range(packets)
    ]
    start, cpu = time.perf_counter(), time.process_time()
    for frame in frames:
        header, arrays = decode(frame, GradientPacket)
        applier.apply(header, arrays)
        if publish:
            encode(
                WeightsMessage(version=applier.version, model=spec),
                {"params": applier.theta.detach().numpy()},
            )
    wall = time.perf_counter() - start
    return packets / wall, (time.process_time() - cpu) / packets * 1e6


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all its threads), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _status(session: zenoh.Session, keys: Keys) -> dict:
    doc = query_json(session, keys.learner_status, timeout=5.0)
    if doc is None:
        raise RuntimeError("the learner stopped answering")
    return doc


def _wait_applied(session: zenoh.Session, keys: Keys, target: int, deadline_s: float) -> dict:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        doc = _status(session, keys)
        g = doc["gradients"]
        if g["applied"] + g["rejected_total"] >= target and g["queued"] == 0:
            return doc
        time.sleep(0.02)
    raise TimeoutError(f"learner did not settle {target} packets in {deadline_s} s")


def distributed(args: argparse.Namespace) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    namespace = f"bench{os.getpid()}"
    router = start_router([endpoint])
    env = dict(os.environ, SEASNAKE_ZENOH_CONNECT=endpoint, SEASNAKE_NAMESPACE=namespace)
    learner = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "seasnake.services.learner",
            "--max-staleness",
            str(BIG),
            "--publish-every",
            str(args.publish_every),
            "--queue-size",
            str(args.packets + 1000),
            "--coalesce-publish" if args.coalesce else "--no-coalesce-publish",
            "--log-level",
            "WARNING",
        ],
        cwd=REPO,
        env=env,
        start_new_session=True,
    )
    session = open_session(BusSettings(zenoh_connect=[endpoint], namespace=namespace))
    keys = Keys(namespace)
    received_weights = [0]
    subscriber = session.declare_subscriber(
        keys.learner_weights, lambda _s: received_weights.__setitem__(0, received_weights[0] + 1)
    )
    publisher = session.declare_publisher(
        keys.learner_gradients_from("bench"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    try:
        end = time.monotonic() + 60
        while query_json(session, keys.learner_status, timeout=1.0) is None:
            if time.monotonic() > end:
                raise TimeoutError("learner did not start")
            time.sleep(0.1)
        n = GradientApplier(window_policy_spec()).num_params
        grad = np.random.default_rng(0).standard_normal(n).astype(np.float32) * 0.01
        seq = 0

        def send(count: int, rate: float | None) -> float:
            nonlocal seq
            first = time.time()
            period = 1.0 / rate if rate else 0.0
            for i in range(count):
                if period:
                    delay = first + i * period - time.time()
                    if delay > 0:
                        time.sleep(delay)
                packet = GradientPacket(
                    actor_id="bench", seq=seq, weights_version=0, sent_at=time.time()
                )
                publisher.put(encode(packet, {"grad": grad}))
                seq += 1
            return first

        send(500, None)  # warm-up
        _wait_applied(session, keys, seq, 60)

        bursts = []
        for _ in range(args.repeats):
            cpu = _cpu_seconds(learner.pid)
            first = send(args.packets, None)
            doc = _wait_applied(session, keys, seq, 120)
            cpu = _cpu_seconds(learner.pid) - cpu  # includes ~20 status polls
            elapsed = doc["last_update_at"] - first  # the learner's clock (same machine)
            bursts.append(
                {
                    "packets_per_s": args.packets / elapsed,
                    "learner_cpu_us_per_packet": cpu / args.packets * 1e6,
                    "latency_ms_p50": doc["latency_ms"]["p50"],
                    "latency_ms_p99": doc["latency_ms"]["p99"],
                }
            )

        paced = []
        for _ in range(args.repeats):
            send(args.paced_packets, args.rate)
            doc = _wait_applied(session, keys, seq, 120)
            paced.append(doc["latency_ms"])
        final = _status(session, keys)
    finally:
        publisher.undeclare()
        subscriber.undeclare()
        session.close()
        os.killpg(learner.pid, signal.SIGTERM)
        learner.wait(timeout=30)
        router.close()
    return {
        "bursts": bursts,
        "paced": paced,
        "rejected": final["gradients"]["rejected"],
        "applied": final["gradients"]["applied"],
        "weights_received_by_subscriber": received_weights[0],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--packets", type=int, default=10_000, help="packets per burst")
    parser.add_argument("--paced-packets", type=int, default=2_000)
    parser.add_argument("--rate", type=float, default=500.0, help="paced packets/s")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--publish-every", type=int, default=1)
    parser.add_argument(
        "--no-coalesce",
        dest="coalesce",
        action="store_false",
        help="publish every k-th version even while a backlog drains",
    )
    parser.add_argument("--json", action="store_true", help="print raw results as JSON")
    args = parser.parse_args()
    torch.set_num_threads(1)

    baseline = [in_process(args.packets, publish=False) for _ in range(args.repeats)]
    baseline_pub = [in_process(args.packets, publish=True) for _ in range(args.repeats)]
    result = distributed(args)
    baseline += [in_process(args.packets, publish=False) for _ in range(args.repeats)]
    rate = statistics.median(b["packets_per_s"] for b in result["bursts"])
    cpu = statistics.median(b["learner_cpu_us_per_packet"] for b in result["bursts"])
    in_rate = statistics.median(b[0] for b in baseline)
    in_cpu = statistics.median(b[1] for b in baseline)
    summary = {
        "in_process_packets_per_s": in_rate,
        "in_process_cpu_us_per_packet": in_cpu,
        "in_process_with_weights_encode_packets_per_s": statistics.median(
            b[0] for b in baseline_pub
        ),
        "distributed_packets_per_s": rate,
        "distributed_learner_cpu_us_per_packet": cpu,
        "ratio_packets_per_s_distributed_to_in_process": rate / in_rate,
        "ratio_cpu_per_packet_distributed_to_in_process": cpu / in_cpu,
        "paced_rate": args.rate,
        "paced_latency_ms_p50": statistics.median(p["p50"] for p in result["paced"]),
        "paced_latency_ms_p99": statistics.median(p["p99"] for p in result["paced"]),
        "burst_latency_ms_p99": statistics.median(b["latency_ms_p99"] for b in result["bursts"]),
        "publish_every": args.publish_every,
        "coalesce_publish": args.coalesce,
        "details": result,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    for key, value in summary.items():
        if key != "details":
            print(f"{key:52s} {value:.4g}" if isinstance(value, float) else f"{key:52s} {value}")
    print("rejected:", result["rejected"], " applied:", result["applied"])
    print("weights frames received by the subscriber:", result["weights_received_by_subscriber"])


if __name__ == "__main__":
    main()

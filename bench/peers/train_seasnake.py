"""One seasnake run of the peer comparison: ``seasnake up`` with 2 ``env`` actors.

    .venv/bin/python bench/peers/train_seasnake.py --env cartpole --steps 100000 --out /tmp/s.json

The session is the user's own command, ``seasnake up -p bench/peers/seasnake-<env>.yaml`` (the
``cartpole`` preset with seeds, and its twin on ``seasnake/SnakeWindows-v0``: learner, replay
and 2 A3C env actors, TLS and access control as by default) on a free port. This process
follows the session as ``seasnake up``'s own status line does: with the session's read-only
identity it subscribes to the actors' gradient packets (each carries its env steps and the
returns of the episodes it finished). Start-up is the launch of ``seasnake up`` to the first
gradient packet; memory is the session's process tree then (launcher with its router, learner,
replay, actors). At ``--steps`` env steps (or ``--max-seconds`` after the first packet) the
session gets SIGINT (its clean stop).
Training seconds and steps/s run from the first packet (its env steps not counted) to the last.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from peer_envs import CURVE_WINDOW, add_run_arguments, tree_memory, write_result

from seasnake.common.bus import free_port
from seasnake.services.experiments.training import stop_launcher

HERE = Path(__file__).resolve().parent
SEASNAKE = Path(sys.executable).parent / "seasnake"


class GradientLog:
    """Every accepted-looking gradient packet: (time, env steps, episode returns)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.packets: list[tuple[float, int, list[float]]] = []
        self.steps = 0
        self.bad_frames = 0  # frames that do not decode: counted and reported, not as steps

    def on_sample(self, sample: object) -> None:
        from seasnake.common.codec import FrameError, decode
        from seasnake.common.messages.learner import GradientPacket

        try:
            packet, _ = decode(sample.payload.to_bytes(), GradientPacket)  # type: ignore[attr-defined]
        except FrameError:
            with self.lock:
                self.bad_frames += 1
            return
        with self.lock:
            self.steps += packet.env_steps
            self.packets.append((time.time(), packet.env_steps, list(packet.episode_returns)))


def wait_for(predicate, deadline_s: float, what: str, proc: subprocess.Popen) -> None:
    end = time.monotonic() + deadline_s
    while not predicate():
        if proc.poll() is not None:
            raise SystemExit(f"seasnake up exited ({proc.returncode}) while waiting for {what}")
        if time.monotonic() > end:
            raise SystemExit(f"timed out after {deadline_s:.0f} s waiting for {what}")
        time.sleep(0.05)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_run_arguments(parser, seed=False)  # the preset seeds the session
    parser.add_argument("--timeout", type=float, default=1800.0, help="give up after (s)")
    args = parser.parse_args()

    from seasnake.common.bus import open_session, tls_endpoints
    from seasnake.common.bus_settings import BusSettings
    from seasnake.common.keys import Keys

    run_dir = Path(tempfile.mkdtemp(prefix="peers-seasnake-"))
    listen = f"tcp/127.0.0.1:{free_port()}"
    argv = [
        str(SEASNAKE), "up", "-p", str(HERE / f"seasnake-{args.env}.yaml"),
        "--listen", listen, "--run-dir", str(run_dir), "--duration", str(args.timeout),
    ]  # fmt: skip
    load_start = os.getloadavg()
    launched = time.time()
    with (run_dir / "up.log").open("w") as up_log:  # the child keeps its own descriptor
        proc = subprocess.Popen(argv, stdout=up_log, stderr=subprocess.STDOUT)
    reader = run_dir / "credentials" / "reader"
    try:
        manifest = run_dir / "credentials" / "router" / "identities.json"
        wait_for(manifest.exists, 120, "the session's credentials", proc)
        log = GradientLog()
        session = None
        while session is None:  # the router starts right after the credentials are written
            try:
                bus = BusSettings(zenoh_connect=[tls_endpoints([listen])[0]], credentials=reader)
                session = open_session(bus)
            except Exception:
                if proc.poll() is not None or time.time() - launched > 120:
                    raise
                time.sleep(0.2)
        subscriber = session.declare_subscriber(Keys("default").learner_gradients, log.on_sample)
        wait_for(lambda: log.packets, 300, "the first gradient", proc)
        startup = log.packets[0][0] - launched
        memory = tree_memory(proc.pid)
        deadline = log.packets[0][0] + (args.max_seconds or float("inf"))
        wait_for(
            lambda: log.steps >= args.steps or time.time() >= deadline,
            args.timeout, f"{args.steps} env steps", proc,
        )  # fmt: skip
        with log.lock:
            packets = list(log.packets)
        subscriber.undeclare()
        session.close()
    finally:
        stop_launcher(proc, timeout_s=120)
    started = packets[0][0]
    train_s = packets[-1][0] - started
    steps_after_first = sum(p[1] for p in packets[1:])
    total, returns = 0, []
    seconds, steps, mean = [], [], []
    for t, n, finished in packets:
        total += n
        for value in finished:
            returns.append(value)
            seconds.append(t - started)
            steps.append(float(total))
            mean.append(sum(returns[-CURVE_WINDOW:]) / len(returns[-CURVE_WINDOW:]))
    write_result(
        args.out,
        {
            "framework": "seasnake A3C (seasnake up, 2 env actors)",
            "env": args.env,
            "seed": 0,
            "startup_s": round(startup, 2),
            "memory": memory,
            "train_s": round(train_s, 2),
            "env_steps": total,
            "steps_per_s": round(steps_after_first / train_s, 1),
            "load_start": load_start,
            "load_end": os.getloadavg(),
            "up_exit": proc.returncode,
            "bad_gradient_frames": log.bad_frames,
            "run_dir": str(run_dir),
            "curve": {"seconds": seconds, "steps": steps, "mean_return": mean},
        },
    )


if __name__ == "__main__":
    main()

"""Online learning's throughput (issue 23, item 2): window-transitions per second of the two
online shapes against the bare physics loop, and the learner's updates per second.

- ``physics``: the bare physics loop, ``pybullet.stepSimulation`` x 8 sub-steps per control step
  replaying a recorded gait (``bench_env.py``'s baseline), control steps per CPU second of one
  process: what one core can simulate at all.
- ``env xN``: N ``seasnake actor env --env seasnake/SnakeWindows-v0`` processes (each one whole
  snake, its 6 windows as 6 rows of the one shared policy), pushing A3C gradients to a real
  learner (the window policy, Adam 1e-4: real updates) and streaming every transition to a
  real replay server, over a real router.
- ``windows``: the robot's deployment shape, ``body`` + 6 ``window`` processes in lockstep.

Each shape runs on its own router, replay and learner, measured over ``--seconds`` once every
actor is up and learning (``--repeat`` rounds, interleaved), from the gradients' ``env_steps``
(env shape) or the body's published steps (window shape), and the learner's ``updates``.
``per core, of physics`` divides a session's control steps/s by the 2 cores it may use and by
the bare loop's steps per CPU second measured at the start of the same round. The CPU each
process used comes from ``/proc`` over the same interval.

    .venv/bin/python bench/bench_online_throughput.py [--seconds 30] [--repeat 2] [--json]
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

import torch
from bench_actors import count_over, halt, spawn, spawn_router
from bench_env import _recorded_angles, _time_world

from seasnake.common.bus import free_port, open_session, wait_for_json
from seasnake.common.bus_settings import BusSettings
from seasnake.common.keys import Keys
from seasnake.common.messages.body import BodyStep
from seasnake.common.messages.learner import GradientPacket

CORES = 2
WINDOWS = 6


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of one process (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bare_physics(repeat: int, steps: int = 400) -> float:
    """Control steps per CPU second of the bare physics loop (least time of ``repeat``)."""
    angles = _recorded_angles(steps)
    return steps / min(_time_world(angles, raw=True) for _ in range(repeat))


def run_shape(shape: str, copies: int, seconds: float) -> dict[str, object]:
    """One session of ``shape`` ("env" with ``copies`` processes, or "windows"), measured."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = BusSettings(zenoh_connect=[endpoint], namespace=f"online{os.getpid()}{shape}{copies}")
    env = {**os.environ, "SEASNAKE_ZENOH_CONNECT": endpoint, "SEASNAKE_NAMESPACE": bus.namespace}
    replay_dir = Path(f"/tmp/seasnake-bench-online-{os.getpid()}")
    procs: dict[str, subprocess.Popen] = {"router": spawn_router(endpoint)}
    keys = Keys(bus.namespace)
    session = None
    try:
        procs["replay"] = spawn(
            ["-m", "seasnake.cli.app", "replay", "--data-dir", str(replay_dir)], env
        )
        procs["learner"] = spawn(["-m", "seasnake.cli.app", "learner"], env)
        session = open_session(bus)
        wait_for_json(session, keys.learner_status, 180)
        wait_for_json(session, keys.replay_status, 180)
        actor = ["-m", "seasnake.services.actors"]
        if shape == "env":
            for i in range(copies):
                procs[f"env-{i}"] = spawn(
                    [*actor, "env", "--env", "seasnake/SnakeWindows-v0", "--seed", str(i)], env
                )
            alive = copies
        else:
            procs["body"] = spawn([*actor, "body", "--seed", "0"], env)
            for j in range(WINDOWS):
                procs[f"window-{j}"] = spawn([*actor, "window", "--window", str(j)], env)
            alive = 1 + WINDOWS
        deadline = time.monotonic() + 180
        while True:
            status = wait_for_json(session, keys.learner_status, 10)
            if status.get("actors_alive", 0) >= alive and status["updates"] >= 2 * copies:
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"{shape} x{copies}: the actors did not start: {status}")
            time.sleep(0.5)
        time.sleep(2.0)  # every actor past its first rollout
        before = {name: cpu_seconds(p.pid) for name, p in procs.items()}
        updates_before = wait_for_json(session, keys.learner_status, 10)["updates"]
        start = time.monotonic()
        if shape == "env":
            rate = count_over(session, keys.learner_gradients, GradientPacket, seconds, "env_steps")
        else:
            rate = count_over(session, keys.body_step("body-0"), BodyStep, seconds, None)
        updates = wait_for_json(session, keys.learner_status, 10)["updates"] - updates_before
        elapsed = time.monotonic() - start
        cores = {
            name: round((cpu_seconds(p.pid) - before[name]) / elapsed, 3)
            for name, p in procs.items()
        }
    finally:
        if session is not None:
            session.close()
        halt(list(procs.values()))
        subprocess.run(["rm", "-rf", str(replay_dir)], check=False)
    return {
        "shape": shape if shape == "windows" else f"env x{copies}",
        "control_steps_per_s": round(rate, 1),
        "window_transitions_per_s": round(rate * WINDOWS, 1),
        "updates_per_s": round(updates / elapsed, 2),
        "cores_by_process": cores,
        "cores_used": round(sum(cores.values()), 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    torch.set_num_threads(1)
    load = os.getloadavg()
    physics, rounds = [], []
    for _ in range(args.repeat):  # interleaved, so a load swing hits every shape alike
        bare = bare_physics(3)
        physics.append(bare)
        for shape, copies in (("env", 1), ("env", 2), ("windows", 1)):
            result = run_shape(shape, copies, args.seconds)
            # against this round's own bare loop: the machine's speed drifts between rounds
            result["per_core_of_physics"] = round(
                float(result["control_steps_per_s"]) / CORES / bare,  # type: ignore[arg-type]
                3,
            )
            rounds.append(result)
    table = []
    for name in dict.fromkeys(str(r["shape"]) for r in rounds):
        mine = [r for r in rounds if r["shape"] == name]
        steps = statistics.median(float(r["control_steps_per_s"]) for r in mine)  # type: ignore[arg-type]
        table.append(
            {
                "shape": name,
                "control_steps_per_s": [r["control_steps_per_s"] for r in mine],
                "window_transitions_per_s": round(steps * WINDOWS, 1),
                "per_core_of_physics": [r["per_core_of_physics"] for r in mine],
                "updates_per_s": [r["updates_per_s"] for r in mine],
                "cores_used": [r["cores_used"] for r in mine],
                "cores_by_process": mine[-1]["cores_by_process"],
            }
        )
    report = {
        "load_at_start": [round(x, 2) for x in load],
        "load_at_end": [round(x, 2) for x in os.getloadavg()],
        "physics_steps_per_cpu_s": [round(p, 1) for p in physics],
        "shapes": table,
    }
    if args.json:
        print(json.dumps(report))
        return
    print(f"load {report['load_at_start']} -> {report['load_at_end']}")
    print(
        f"bare physics loop, each round: {report['physics_steps_per_cpu_s']} control steps per "
        f"CPU second (x{WINDOWS} window-transitions)"
    )
    print("| shape | control steps/s | window-transitions/s | per core, of physics | updates/s |")
    print("|---|---|---|---|---|")
    for row in table:
        print(
            f"| {row['shape']} | {row['control_steps_per_s']} | {row['window_transitions_per_s']}"
            f" | {row['per_core_of_physics']} | {row['updates_per_s']} |"
        )
    print(f"raw: {json.dumps(report)}")


if __name__ == "__main__":
    main()

"""Benchmark of ``seasnake/SnakeWindows-v0`` against raw PyBullet stepping of the same bodies,
and of simulated trials generated per minute.

Same arena (default peg array), same run, CPU time of this process (the machine is shared, so
wall time mostly measures the other tenants), least of ``--repeat`` interleaved runs of
``--steps`` control steps each:

- ``physics``: only ``pybullet.stepSimulation`` x substeps per control step, the bodies holding
  a recorded gait (the physical limit: what any controller must at least pay);
- ``world``: :meth:`SnakeWorld.step` (joint commands, the physics, the torque readout every
  sub-step and the torque sensors' model) replaying the same recorded commanded angles;
- ``env``: ``SnakeWindowsEnv.step`` with a fixed action (controller, observation, reward, info,
  checks on top of ``world``); ``env_over_own_physics`` divides an env run by the CPU time it
  spent inside ``stepSimulation`` itself (the same bodies; the replayed motion of ``physics``
  is the same command sequence, so it differs only in what the sensors feed back).

Then ``--trials`` 15-s compliant trials with ``generate_trials(workers=2)`` (wall time, 2 worker
processes) for trials per minute on the 2 cores.

    .venv/bin/python bench/bench_env.py [--steps 400] [--repeat 3] [--trials 4] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import pybullet as pb

from seasnake.common.envs.snake_windows import SnakeWindowsEnv
from seasnake.common.shape_control import NO_CHANGE
from seasnake.common.sim_trials import generate_trials

ARENA = 3


def _recorded_angles(steps: int) -> np.ndarray:
    """Commanded angles of an env episode with a fixed action (replayed by the baselines)."""
    env = SnakeWindowsEnv(episode_seconds=steps * np.pi / 160 + 1)
    env.reset(options={"arena_seed": ARENA})
    angles = []
    for _ in range(steps):
        env.step(np.full(6, NO_CHANGE))
        angles.append(env.controller.angles)
    env.close()
    return np.array(angles)


def _time_env(steps: int, clock_physics: bool = False) -> tuple[float, float]:
    """CPU time of ``steps`` env steps; with ``clock_physics``, also the part of it spent inside
    ``stepSimulation`` (the env's own physics). The
    clock calls around every sub-step (~1 us each) slow the run, so the timed ``env`` runs are
    separate runs without them."""
    env = SnakeWindowsEnv(episode_seconds=steps * np.pi / 160 + 1)
    env.reset(options={"arena_seed": ARENA})
    action = np.full(6, NO_CHANGE)
    step_physics, clock = pb.stepSimulation, time.process_time
    inside = [0.0]

    def timed_step(*args: object, **kwargs: object) -> None:
        before = clock()
        step_physics(*args, **kwargs)
        inside[0] += clock() - before

    if clock_physics:
        pb.stepSimulation = timed_step  # SnakeWorld.step looks it up at every call
    try:
        start = clock()
        for _ in range(steps):
            env.step(action)
        elapsed = clock() - start
    finally:
        pb.stepSimulation = step_physics
    env.close()
    return elapsed, inside[0]


def _time_world(angles: np.ndarray, raw: bool) -> float:
    env = SnakeWindowsEnv(episode_seconds=len(angles) * np.pi / 160 + 1)
    env.reset(options={"arena_seed": ARENA})
    world = env.world
    client, substeps = world.client, world.spec.substeps
    start = time.process_time()
    for command in angles:
        if raw:
            world.body.command(command)
            for _ in range(substeps):
                pb.stepSimulation(physicsClientId=client)
        else:
            world.step(command)
    elapsed = time.process_time() - start
    env.close()
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    angles = _recorded_angles(args.steps)
    times: dict[str, list[float]] = {"physics": [], "world": [], "env": []}
    own_share = []  # per env run: CPU time inside stepSimulation / the run's CPU time
    for _ in range(args.repeat):  # interleaved, so load swings hit every mode alike
        times["physics"].append(_time_world(angles, raw=True))
        times["world"].append(_time_world(angles, raw=False))
        times["env"].append(_time_env(args.steps)[0])
        elapsed, inside = _time_env(args.steps, clock_physics=True)
        own_share.append(inside / elapsed)
    physics, world, env = (min(times[mode]) for mode in ("physics", "world", "env"))
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        generate_trials(args.trials, 15.0, 2, seed=0, out=Path(tmp) / "bench.mcap")
        wall = time.perf_counter() - start
    report = {
        "control_steps": args.steps,
        "physics_steps_per_s": round(args.steps / physics, 1),
        "world_steps_per_s": round(args.steps / world, 1),
        "env_steps_per_s": round(args.steps / env, 1),
        "env_over_physics": round(env / physics, 3),
        "env_over_world": round(env / world, 3),
        "world_over_physics": round(world / physics, 3),
        # an env run against its own time inside stepSimulation (same motion; the clock calls
        # count on the env's side, so this errs high); median over the repeats
        "env_over_own_physics": round(1 / float(np.median(own_share)), 3),
        "trials": args.trials,
        "trials_wall_s": round(wall, 1),
        "trials_per_minute_2_workers": round(args.trials / wall * 60, 2),
    }
    if args.json:
        print(json.dumps(report))
    else:
        for key, value in report.items():
            print(f"{key}: {value}")


if __name__ == "__main__":
    main()

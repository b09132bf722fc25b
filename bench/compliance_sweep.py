"""Does compliance matter among the pegs? The compliant controller against the open-loop gait,
for one simulator variant, on calibration arenas that are neither evaluation nor training ones.

Issue 13 asks to calibrate the simulator against the robot's compliant logs only, then freeze
it. This prints, for a variant given as ``WorldSpec`` / ``SnakeBodySpec`` / ``PegArraySpec``
fields, what the calibration compares with the logs (the compliant controller's cycles per
metre, their spread, its lateral torques) and, beside them, the open-loop gait (every window
"no change") on the same arenas: the calibration figure of docs/sim.md. No learned policy is
involved, so nothing here can be tuned against one.

    .venv/bin/python bench/compliance_sweep.py --trials 12 --world '{"peg_friction": 0.4}'
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

#: arena seeds of the sweep: far from the evaluation arrays' (common.evaluation.evaluation_seeds)
#: and the generator's streams, so a variant is chosen on arenas nothing is scored on later
CALIBRATION_SEED_BASE = 900_000
LATERAL = slice(0, 15, 2)


def _specs(world: dict, body: dict, pegs: dict):
    from seasnake.common.sim.peg_array import PegArraySpec
    from seasnake.common.sim.snake_body import SnakeBodySpec
    from seasnake.common.sim.world import WorldSpec

    world_spec = WorldSpec(**{**world, "body": SnakeBodySpec(**body)})
    return world_spec, PegArraySpec(**pegs)


def _trial(job: tuple[str, int, float, dict, dict, dict]) -> dict:
    """One controller ("compliant" or "open-loop") in one arena: score and lateral torques."""
    from seasnake.common.shape_control import NO_CHANGE, ShapeController, ShapeParams
    from seasnake.common.sim.peg_array import sample_arena
    from seasnake.common.sim.robot import SimulatedSnake, start_angles
    from seasnake.common.sim.world import SnakeWorld
    from seasnake.common.window_mdp import cycles_per_metre

    controller_name, seed, seconds, world, body, pegs = job
    world_spec, peg_spec = _specs(world, body, pegs)
    params = ShapeParams()
    mode = "compliant" if controller_name == "compliant" else "policy"
    controller = ShapeController(params, mode=mode)
    arena = sample_arena(seed, peg_spec, world_spec.body, start_angles(params))
    steps = max(1, round(seconds / params.dt))
    positions, torques = [], []
    with SnakeWorld(world_spec) as sim_world:
        snake = SimulatedSnake(sim_world, controller)
        snake.reset(arena)
        for _ in range(steps):
            actions = None if mode == "compliant" else np.full(params.n_windows, NO_CHANGE)
            record = snake.record_step(actions)
            positions.append(record.position)
            torques.append(record.tau_ext[LATERAL])
    positions_array = np.array(positions)
    metres = float(np.linalg.norm(positions_array[-1, [0, 2]] - positions_array[0, [0, 2]]))
    return {
        "controller": controller_name,
        "seed": seed,
        "cycles_per_m": float(cycles_per_metre(positions_array)),
        "metres": metres,
        "lateral_abs_tau": np.abs(np.array(torques)).ravel(),
    }


def summarize(rows: list[dict], controller: str) -> dict:
    chosen = [r for r in rows if r["controller"] == controller]
    scores = np.array([r["cycles_per_m"] for r in chosen])
    tau = np.concatenate([r["lateral_abs_tau"] for r in chosen])
    return {
        "per_trial": scores.round(2).tolist(),
        "mean": round(float(np.nanmean(scores)), 3),
        "variance": round(float(np.nanvar(scores)), 3),
        "below_0.3m": int(sum(r["metres"] < 0.3 for r in chosen)),
        "lateral_tau_p50_p90_p99": np.percentile(tau, [50, 90, 99]).round(2).tolist(),
    }


def main() -> None:
    from seasnake.common.process_pool import pool_map

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=12)
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--world", default="{}", help="WorldSpec fields as JSON")
    parser.add_argument("--body", default="{}", help="SnakeBodySpec fields as JSON")
    parser.add_argument("--pegs", default="{}", help="PegArraySpec fields as JSON")
    parser.add_argument("--first-seed", type=int, default=0, help="offset in the sweep's seeds")
    parser.add_argument("--label", default="")
    args = parser.parse_args()
    world, body, pegs = json.loads(args.world), json.loads(args.body), json.loads(args.pegs)
    seeds = [CALIBRATION_SEED_BASE + args.first_seed + k for k in range(args.trials)]
    jobs = [
        (controller, seed, args.seconds, world, body, pegs)
        for seed in seeds
        for controller in ("compliant", "open-loop")
    ]
    started = time.monotonic()
    rows = pool_map(_trial, jobs, args.workers)
    compliant, open_loop = summarize(rows, "compliant"), summarize(rows, "open-loop")
    report = {
        "label": args.label,
        "world": world,
        "body": body,
        "pegs": pegs,
        "trials": args.trials,
        "first_seed": args.first_seed,
        "compliant": compliant,
        "open_loop": open_loop,
        # > 0: the open loop needs more cycles per metre, i.e. compliance helps
        "open_loop_vs_compliant": round(open_loop["mean"] / compliant["mean"] - 1.0, 3),
        "wall_s": round(time.monotonic() - started, 1),
    }
    print(json.dumps(report))


if __name__ == "__main__":
    main()

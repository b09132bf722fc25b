"""Which peg arrays trap the compliant snake: per-seed scores with contact and start-hole figures.

``bench/sim_calibration.py`` gives the pooled calibration figures; this sweep adds, seed by seed,
why a trial scored what it did: how often any peg was within reach of the body (a trapped snake
undulates with nothing to push on), and the largest hole next to the start pose (what taking a
lattice peg out for the start pose leaves). Every trial is the compliant controller with the
robot's gains, as in ``sim_calibration.py``; pooled figures use its :func:`figures`.

    .venv/bin/python bench/peg_layout_sweep.py --seeds 24 --workers 2 \
        --pegs '{"layout": "poisson"}' [--first-seed 0] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: Real compliant runs' score range (8 logs, cycles per metre), and the margin called "near".
REAL_RANGE = (2.75, 4.60)
NEAR = 0.25
#: A peg counts as within reach when its surface is this close to the body's (metres).
CONTACT_MARGIN = 0.01
#: Control steps between two contact checks.
CONTACT_EVERY = 4


def hole_next_to_start(arena, body, angles: np.ndarray) -> float:
    """Largest distance to the nearest peg centre over ground points within 0.3 m of the start
    pose's centre line (2 cm grid): a peg taken out for the start pose leaves a hole of about a
    lattice spacing (0.25 m) where the body can curl up with nothing to push on."""
    from seasnake.common.sim.peg_array import _segment_distances, body_outline

    if len(arena.pegs) == 0:
        return math.inf
    outline = body_outline(body, arena.head_xy, arena.heading, angles)
    xs = np.arange(-0.9, 0.9, 0.02)
    probes = np.stack(np.meshgrid(xs, xs), axis=-1).reshape(-1, 2) + outline.mean(axis=0)
    probes = probes[_segment_distances(probes, outline[:-1], outline[1:]).min(axis=1) < 0.3]
    return float(np.linalg.norm(probes[:, None] - arena.pegs[None], axis=-1).min(axis=1).max())


def run_trial(job: tuple[int, float, dict]) -> dict:
    """One compliant trial of ``seed`` with the given PegArraySpec fields; arrays and figures."""
    import torch

    from seasnake.common.shape_control import ShapeController
    from seasnake.common.shape_params import ShapeParams
    from seasnake.common.sim.peg_array import PegArraySpec, sample_arena
    from seasnake.common.sim.robot import SimulatedSnake, start_angles
    from seasnake.common.sim.world import SnakeWorld, WorldSpec
    from seasnake.common.window_mdp import cycles_per_metre

    torch.set_num_threads(1)
    seed, seconds, fields = job
    params = ShapeParams()
    world_spec = WorldSpec()
    peg_spec = PegArraySpec(**fields)
    body = world_spec.body
    arena = sample_arena(seed, peg_spec, body, start_angles(params))
    controller = ShapeController(params, mode="compliant")
    steps = max(1, round(seconds / params.dt))
    reach = arena.peg_radius + body.radius + CONTACT_MARGIN
    records, contacts = [], []
    with SnakeWorld(world_spec) as world:
        snake = SimulatedSnake(world, controller)
        snake.reset(arena)
        for k in range(steps):
            records.append(snake.record_step())
            if k % CONTACT_EVERY == 0 and len(arena.pegs):
                links = world.body.link_positions()[:, :2]
                d = np.linalg.norm(arena.pegs[:, None] - links[None], axis=-1).min(axis=1)
                contacts.append(int((d <= reach).sum()))
    position = np.array([r.position for r in records])
    contacts_arr = np.array(contacts) if contacts else np.zeros(1)
    return {
        "seed": seed,
        "score": cycles_per_metre(position),
        "metres": float(np.linalg.norm(position[-1, [0, 2]] - position[0, [0, 2]])),
        "pegs": len(arena.pegs),
        "contact_share": float((contacts_arr > 0).mean()),
        "pegs_in_reach_mean": float(contacts_arr.mean()),
        "start_hole": hole_next_to_start(arena, body, start_angles(params)),
        "tau_ext": np.array([r.tau_ext for r in records]),
        "angles": np.array([r.angles for r in records]),
        "desired_shape": np.array([r.desired_shape for r in records]),
        "position": position,
    }


def summary(results: list[dict]) -> dict:
    """Per-seed rows and the pooled calibration figures of ``sim_calibration.figures``."""
    from sim_calibration import figures

    trials = [
        SimpleNamespace(
            tau_ext=r["tau_ext"],
            angles=r["angles"],
            desired_shape=r["desired_shape"],
            position=r["position"],
            steps=len(r["position"]),
        )
        for r in results
    ]
    pooled = figures(trials)
    low, high = REAL_RANGE
    scores = np.array([r["score"] for r in results])
    rows = [
        {
            "seed": r["seed"],
            "cycles_per_m": round(r["score"], 3),
            "metres": round(r["metres"], 3),
            "pegs": r["pegs"],
            "contact_share": round(r["contact_share"], 3),
            "pegs_in_reach_mean": round(r["pegs_in_reach_mean"], 2),
            "start_hole_m": round(r["start_hole"], 3),
            "lateral_tau_p90": round(float(np.percentile(np.abs(r["tau_ext"][:, 0:15:2]), 90)), 2),
            "final_amplitudes_2_5": r["desired_shape"][-1, 2:6].round(2).tolist(),
        }
        for r in results
    ]
    pooled["outside_real_range"] = int(((scores < low) | (scores > high)).sum())
    pooled["outside_near_real_range"] = int(((scores < low - NEAR) | (scores > high + NEAR)).sum())
    pooled["cycles_per_m_median"] = round(float(np.median(scores)), 3)
    pooled["contact_share_mean"] = round(float(np.mean([r["contact_share"] for r in results])), 3)
    return {"pooled": pooled, "per_seed": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=24)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--pegs", default="{}", help="PegArraySpec fields as JSON")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    fields = json.loads(args.pegs)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = [(seed, args.seconds, fields) for seed in seeds]
    with multiprocessing.get_context("forkserver").Pool(args.workers) as pool:
        results = pool.map(run_trial, jobs)
    report = {"pegs": fields, **summary(results)}
    if args.json:
        print(json.dumps(report))
        return
    print(f"pegs: {fields}")
    for key, value in report["pooled"].items():
        print(f"  {key}: {value}")
    for row in report["per_seed"]:
        print("  " + " ".join(f"{k}={v}" for k, v in row.items()))


if __name__ == "__main__":
    main()

"""Calibration figures of the simulated snake against the robot's compliant logs (docs/sim.md).

For the real logs (``../shared/data/hardware-trials/compliant``, read with the project's importer)
and for N seeded simulated 15-s compliant trials (the robot's gains), prints: cycles per metre,
measured |tau| percentiles of lateral and dorsal joints, the correlation of each lateral torque
with the commanded angle, the final window amplitudes, and (simulation) the same on open ground.

    .venv/bin/python bench/sim_calibration.py --trials 12 --workers 2 [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
COMPLIANT_LOGS = REPO.parent / "shared" / "data" / "hardware-trials" / "compliant"
LATERAL = slice(0, 15, 2)  # joints 1, 3, ..., 15
DORSAL = slice(1, 15, 2)  # joints 2, ..., 14 (16 holds the tail at -pi/2)


def figures(trials: list) -> dict[str, object]:
    """The calibration figures of a list of Trial records."""
    from seasnake.common.window_mdp import cycles_per_metre

    tau = np.concatenate([t.tau_ext for t in trials])
    lateral = np.abs(tau[:, LATERAL]).ravel()
    dorsal = np.abs(tau[:, DORSAL]).ravel()
    correlations = []
    for t in trials:
        angle = t.angles[:-1, LATERAL].ravel()  # commanded by step k, measured at step k+1
        torque = t.tau_ext[1:, LATERAL].ravel()
        correlations.append(float(np.corrcoef(angle, torque)[0, 1]))
    final_amplitudes = np.array([t.desired_shape[-1, 2:6] for t in trials])  # windows 2..5
    scores = [cycles_per_metre(t.position) for t in trials]
    metres = [float(np.linalg.norm(t.position[-1, [0, 2]] - t.position[0, [0, 2]])) for t in trials]
    return {
        "trials": len(trials),
        "cycles_per_m": [round(s, 3) for s in scores],
        "cycles_per_m_mean": round(float(np.nanmean(scores)), 3),
        "cycles_per_m_range": [round(float(np.nanmin(scores)), 3), round(max(scores), 3)],
        "lateral_tau_p50_p90_p99": np.percentile(lateral, [50, 90, 99]).round(2).tolist(),
        "dorsal_tau_p50_p90": np.percentile(dorsal, [50, 90]).round(2).tolist(),
        # how smooth the signal is: std of the lateral torques' change from one step to the next
        "lateral_tau_step_change_std": round(
            float(np.concatenate([np.diff(t.tau_ext[:, LATERAL], axis=0) for t in trials]).std()),
            3,
        ),
        "tau_angle_correlation_mean": round(float(np.mean(correlations)), 2),
        "final_amplitude_range_windows_2_5": [
            round(float(final_amplitudes.min()), 2),
            round(float(final_amplitudes.max()), 2),
        ],
        "final_amplitude_mean_windows_2_5": round(float(final_amplitudes.mean()), 2),
        "seconds_mean": round(float(np.mean([t.steps for t in trials])) * math.pi / 160, 1),
        "ground_metres_mean": round(float(np.mean(metres)), 2),
    }


def _sim(job: tuple[int, float, dict, dict]):
    from seasnake.common.sim.peg_array import PegArraySpec
    from seasnake.common.sim.world import WorldSpec
    from seasnake.common.sim_trials import run_compliant_trial

    seed, seconds, pegs, world = job
    return run_compliant_trial(
        seed,
        seconds,
        randomize_gains=False,
        pegs=PegArraySpec(**pegs),
        world=WorldSpec(**world),
    )


def open_ground(seconds: float, world: dict) -> dict[str, float]:
    """Displacement per gait cycle and energy on open ground (no pegs)."""
    from seasnake.common.window_mdp import cycles_per_metre

    trial = _sim((1, seconds, {"peg_density": 0.0}, world))
    per_cycle = 1.0 / cycles_per_metre(trial.position)
    return {
        "metres_per_cycle": round(float(per_cycle), 4),
        "metres_total": round(
            float(np.linalg.norm(trial.position[-1, [0, 2]] - trial.position[0, [0, 2]])), 4
        ),
        "max_height_m": round(float(np.nanmax(trial.position[:, 1])), 4),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=12)
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--pegs", default="{}", help="PegArraySpec fields as JSON (a sweep)")
    parser.add_argument("--world", default="{}", help="WorldSpec fields as JSON (a sweep)")
    args = parser.parse_args()

    from seasnake.common.hardware_import import import_snake_file

    real = [import_snake_file(p) for p in sorted(COMPLIANT_LOGS.glob("*.snake"))]
    jobs = [
        (seed, args.seconds, json.loads(args.pegs), json.loads(args.world))
        for seed in range(args.trials)
    ]
    with multiprocessing.get_context("forkserver").Pool(args.workers) as pool:
        sim = pool.map(_sim, jobs)
    report = {
        "real_compliant_logs": figures(real),
        "sim_compliant": figures(sim),
        "sim_open_ground": open_ground(args.seconds, json.loads(args.world)),
    }
    if args.json:
        print(json.dumps(report))
    else:
        for name, values in report.items():
            print(name)
            for key, value in values.items():
                print(f"  {key}: {value}")


if __name__ == "__main__":
    main()

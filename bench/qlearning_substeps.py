"""Sub-steps per 0.2 s iteration of the cube snake: motion and joint tracking against cost.

The same 3000 random joint moves at several (sub-steps, solver iterations); prints ms per
iteration (wall, this machine), mean centre-of-mass motion per iteration, the spread of its x
component, and the 90th percentile of the worst joint's distance to its target after the
iteration. ``docs/qlearning.md`` holds the table and the choice (10 sub-steps, 20 iterations).

    .venv/bin/python bench/qlearning_substeps.py
"""

from __future__ import annotations

import math
import time

import numpy as np

from seasnake.common.sim.snake3joint import CubeSnake, CubeSnakeSpec

CONFIGS = ((10, 10), (10, 20), (20, 10), (20, 20), (100, 50))


def main(iterations: int = 3000) -> None:
    moves = np.random.default_rng(0).integers(-1, 2, (iterations, 3))
    header = (
        "sub-steps (physics dt)",
        "solver iterations",
        "ms / iteration",
        "mean motion / iteration, m",
        "sd of x motion, m",
        "p90 tracking error, deg",
    )
    print("| " + " | ".join(header) + " |")
    print("|---|---|---|---|---|---|")
    for substeps, solver in CONFIGS:
        snake = CubeSnake(CubeSnakeSpec(substeps=substeps, solver_iterations=solver))
        steps, errors = [], []
        start = time.perf_counter()
        for m in moves:
            before = snake.centre_of_mass()
            snake.step(m)
            steps.append(snake.centre_of_mass()[:2] - before[:2])
            errors.append(np.abs(snake.joint_angles() - snake.targets).max())
        elapsed = time.perf_counter() - start
        snake.close()
        d = np.array(steps)
        print(
            f"| {substeps} ({200 / substeps:g} ms) | {solver} | {elapsed / iterations * 1e3:.3f} |"
            f" {np.linalg.norm(d, axis=1).mean():.4f} | {d[:, 0].std():.4f} |"
            f" {math.degrees(float(np.quantile(errors, 0.9))):.1f} |"
        )


if __name__ == "__main__":
    main()

"""What a constant gait can do in the simulator: each window steered to one shape (A*, O*).

A set-point controller in the paper's action space (one increment of 0.005 in A and 0.012 in O
per window and step, ``SnakeWindows-v0``): every window moves its own A_j, O_j one increment
toward (A*, O*) until within half an increment, then holds. From the start shape (pi/2, 3 pi)
a set-point 1.9 from the start's O is reached in 160 steps of the 764. It shows the floor of the
typical array (what any gait needs) and which shapes slow or jam, i.e. how much a window policy
could gain at all, before a learner is blamed for not gaining it.

Score it on development arrays only (``--seed 4242``, the project's development pool: never an
evaluation set's seed). Each row: mean, median and worst cycles/m, and the per-array scores.

    .venv/bin/python bench/shape_setpoint_sweep.py --trials 20 --shapes 1.5708,9.4248 1.5708,8
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from seasnake.common.evaluation import evaluation_seeds, policy_positions
from seasnake.common.process_pool import pool_imap
from seasnake.common.shape_control import NO_CHANGE
from seasnake.common.window_mdp import cycles_per_metre

#: Increments of the paper's action set (shape-control.md).
STEP_A, STEP_O = 0.005, 0.012


def setpoint_actions(states: np.ndarray, a_star: float, o_star: float) -> np.ndarray:
    """Each window's action toward (A*, O*): states ``(6, 7)`` -> action indices ``(6,)``."""
    amplitude, frequency = states[:, 1], states[:, 2]
    i_a = np.where(
        amplitude < a_star - STEP_A / 2, 2, np.where(amplitude > a_star + STEP_A / 2, 0, 1)
    )
    i_o = np.where(
        frequency < o_star - STEP_O / 2, 2, np.where(frequency > o_star + STEP_O / 2, 0, 1)
    )
    return (3 * i_a + i_o).astype(np.int64)


class SetpointPolicy:
    """Every window one increment toward (A*, O*) per step (a :class:`WindowPolicy`)."""

    def __init__(self, a_star: float, o_star: float) -> None:
        self.a_star, self.o_star = a_star, o_star

    def act(self, obs: np.ndarray, greedy: bool = False) -> np.ndarray:
        return setpoint_actions(obs, self.a_star, self.o_star)


def run_setpoint(job: tuple[float, float, int, float]) -> tuple[float, float, int, float]:
    """(A*, O*, arena seed, cycles/m) of one 15-s run (worker-process entry), scored as
    ``common/evaluation.py`` scores a learned policy."""
    a_star, o_star, arena_seed, seconds = job
    positions = policy_positions(SetpointPolicy(a_star, o_star), arena_seed, seconds, True)
    return a_star, o_star, arena_seed, cycles_per_metre(positions)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--seed", type=int, default=4242, help="arrays: the development pool")
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--shapes", nargs="+", default=[f"{np.pi / 2:.4f},{3 * np.pi:.4f}"], help="A*,O* pairs"
    )
    args = parser.parse_args()
    assert NO_CHANGE == 4  # the action numbering setpoint_actions assumes (3 iA + iO)
    shapes = [tuple(float(v) for v in pair.split(",")) for pair in args.shapes]
    seeds = evaluation_seeds(args.seed, args.trials)
    jobs = [(a, o, s, args.seconds) for a, o in shapes for s in seeds]
    scores: dict[tuple[float, float], dict[int, float]] = {shape: {} for shape in shapes}
    for a_star, o_star, arena_seed, score in pool_imap(run_setpoint, jobs, args.workers):
        scores[(a_star, o_star)][arena_seed] = score
    for (a_star, o_star), by_seed in scores.items():
        values = np.array([by_seed[s] for s in seeds])
        print(
            f"A* {a_star:.4f} O* {o_star:.4f}: mean {values.mean():.3f} median "
            f"{np.median(values):.3f} worst {values.max():.2f} above 6: {(values > 6).sum()}"
        )
        print("  " + json.dumps([round(float(v), 3) for v in values]))


if __name__ == "__main__":
    main()

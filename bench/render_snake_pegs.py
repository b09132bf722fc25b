"""Render ``docs/snake-pegs.png``: the simulated snake among the pegs, seen from above, with the
path of its centre of mass during a compliant trial.

    .venv/bin/python bench/render_snake_pegs.py [--seed 2] [--seconds 10] [--out FILE.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from seasnake.common.shape_control import ShapeController
from seasnake.common.sim.peg_array import sample_arena
from seasnake.common.sim.robot import SimulatedSnake, start_angles
from seasnake.common.sim.world import SnakeWorld

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "snake-pegs.png")
    args = parser.parse_args()

    width, height, span = 640, 400, 2.4
    with SnakeWorld() as world:
        snake = SimulatedSnake(world, ShapeController())
        snake.reset(sample_arena(args.seed, None, world.spec.body, start_angles()))
        path = [world.ground_position()]
        for _ in range(round(args.seconds / world.spec.control_dt)):
            snake.step()
            path.append(world.ground_position())
        path = np.array(path)
        body = world.body.link_positions()[:, :2]  # type: ignore[union-attr]
        seen = np.concatenate([path, body])
        centre = (seen.min(axis=0) + seen.max(axis=0)) / 2
        frame = world.render_top_view(width, height, span=span, centre=tuple(centre))
    scale = width / span  # pixels per metre (near-orthographic camera, +y up in the image)
    px = (path[:, 0] - centre[0]) * scale + width / 2
    py = height / 2 - (path[:, 1] - centre[1]) * scale
    fig = plt.figure(figsize=(width / 100, height / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(frame)
    ax.plot(px, py, color="tab:blue", lw=1.5, label=f"centre of mass, {args.seconds:.0f} s")
    ax.plot(px[0], py[0], "o", color="tab:blue", ms=4)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_axis_off()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes)")


if __name__ == "__main__":
    main()

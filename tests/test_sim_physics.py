"""Physical sanity of the simulated snake: no slithering or energy gain on open ground, and
head-first progress through pegs with torques of the robot's order."""

from __future__ import annotations

import numpy as np
import pytest

from seasnake.common.shape_control import ShapeController
from seasnake.common.sim.peg_array import PegArraySpec, sample_arena
from seasnake.common.sim.robot import SimulatedSnake, start_angles
from seasnake.common.sim.world import SnakeWorld, WorldSpec

CYCLE = 177  # control steps per gait cycle (the score's offset)


def run(arena_seed: int, steps: int, pegs: PegArraySpec, world: WorldSpec | None = None):
    """Compliant control for ``steps``; per step: CoM, head, tau_ext (the sensors' readings),
    kinetic energy, height, and the joints' true torques."""
    spec = world if world is not None else WorldSpec()
    arena = sample_arena(arena_seed, pegs, spec.body, start_angles())
    controller = ShapeController()
    rows = []
    with SnakeWorld(spec) as sim:
        snake = SimulatedSnake(sim, controller)
        snake.reset(arena)
        for _ in range(steps):
            snake.step()
            links = sim.body.link_positions()  # type: ignore[union-attr]
            rows.append(
                (
                    sim.ground_position(),
                    links[0, :2],
                    snake.tau_ext,
                    sim.body.kinetic_energy(),  # type: ignore[union-attr]
                    links[:-1, 2].max(),
                    sim.true_torques,
                )
            )
        amplitudes = controller.x[:6]
    com, head, tau, energy, height, true_tau = (
        np.array(column) for column in zip(*rows, strict=True)
    )
    return com, head, tau, energy, height, amplitudes, true_tau


def test_open_ground_no_slithering_no_jitter_no_energy_gain() -> None:
    """Isotropic low friction and no pegs: a serpenoid cannot push off anything."""
    com, _, _, energy, height, _, tau = run(1, 2 * CYCLE + 10, PegArraySpec(peg_density=0))
    per_cycle = np.linalg.norm(com[CYCLE:] - com[:-CYCLE], axis=1).mean()
    assert per_cycle < 0.03  # a few centimetres per cycle at most
    assert height.max() < 0.03  # the modules stay on the ground (radius 2.55 cm)
    # J (3.3 kg): nothing slides away; the peak is the first window shift, where the robot's
    # controller doubles the wave's speed for one step (a quirk the logs contain).
    assert energy.max() < 0.5 and np.median(energy) < 0.01
    first, second = energy[10:CYCLE].max(), energy[CYCLE:].max()
    assert second <= first  # no energy gained cycle over cycle
    # no spikes in the true joint torques (the physics, before the sensors); the peak (5.2 N m)
    # is the same window-shift step as the energy's
    assert np.percentile(np.abs(tau), 99) < 2.5 and np.abs(tau).max() < 6.0


@pytest.fixture(scope="module")
def through_pegs():
    return run(2, 2 * CYCLE + 40, PegArraySpec())


def test_head_first_progress_through_pegs(through_pegs) -> None:
    com, head, *_ = through_pegs
    forward = head[0] - com[0]
    forward /= np.linalg.norm(forward)
    advance = float((com[-1] - com[0]) @ forward)
    assert advance > 0.2  # metres in ~2 cycles, head first
    per_cycle = np.linalg.norm(com[CYCLE:] - com[:-CYCLE], axis=1).mean()
    assert 0.12 < per_cycle < 0.6  # 1.7 to 8 cycles per metre


def test_torques_and_amplitudes_of_the_robots_order(through_pegs) -> None:
    *_, tau, _energy, height, amplitudes, _true_tau = through_pegs
    lateral = np.abs(tau[:, 0:15:2])
    dorsal = np.abs(tau[:, 1:15:2])
    assert 0.3 < np.median(lateral) < 1.5  # robot: 0.7 N m
    assert 0.6 < np.percentile(lateral, 90) < 4.5  # robot: 2.1
    assert np.median(dorsal) < 0.3  # robot: about 0.2
    assert np.abs(tau).max() <= 7.0 + 1e-6  # the joints' limit
    assert height.max() < 0.06
    # The windows on the body respond (robot: 1.4 to 1.9 rad), not pinned at A0 + tauD/K.
    pinned = np.pi / 4 + 3 / 4
    assert np.abs(amplitudes[2:] - pinned).max() > 0.05

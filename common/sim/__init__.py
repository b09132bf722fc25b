"""The simulated SEA snake in PyBullet: body, peg arrays, world, and the controller in the loop.

- :mod:`common.sim.snake_body`: the 16-module body generated in code, position-controlled joints,
  the measured torques (``tau_ext``) and their sign convention;
- :mod:`common.sim.peg_array`: seeded peg arrays and start poses (:class:`Arena`);
- :mod:`common.sim.world`: one trial's PyBullet world, stepped one control step at a time;
- :mod:`common.sim.robot`: a :class:`~common.shape_control.ShapeController` driving the body.

The calibration against the robot's logs is in ``docs/sim.md``.
"""

from common.sim.peg_array import Arena, PegArraySpec, sample_arena
from common.sim.robot import SimulatedSnake, start_angles
from common.sim.snake_body import SnakeBody, SnakeBodySpec
from common.sim.world import SnakeWorld, WorldSpec

__all__ = [
    "Arena",
    "PegArraySpec",
    "SimulatedSnake",
    "SnakeBody",
    "SnakeBodySpec",
    "SnakeWorld",
    "WorldSpec",
    "sample_arena",
    "start_angles",
]

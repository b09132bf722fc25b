"""The simulated SEA snake in PyBullet: body, peg arrays, world, and the controller in the loop.

- :mod:`seasnake.common.sim.snake_body`: the 16-module body generated in code, position-controlled
  joints,
  the measured torques (``tau_ext``) and their sign convention;
- :mod:`seasnake.common.sim.peg_array`: seeded peg arrays and start poses (:class:`Arena`);
- :mod:`seasnake.common.sim.world`: one trial's PyBullet world, stepped one control step at a time;
- :mod:`seasnake.common.sim.robot`: a :class:`~seasnake.common.shape_control.ShapeController`
  driving the body.

The calibration against the robot's logs is in ``docs/sim.md``.
"""

from seasnake.common.sim.peg_array import Arena, PegArraySpec, sample_arena
from seasnake.common.sim.robot import SimulatedSnake, start_angles
from seasnake.common.sim.snake_body import SnakeBody, SnakeBodySpec
from seasnake.common.sim.world import SnakeWorld, WorldSpec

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

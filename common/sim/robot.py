"""The shape controller in the loop with the simulated body: one robot, one control step at a time.

:class:`SimulatedSnake` is what the environment and the trial generator share, so a simulated
trial and an environment episode from the same arena start identically:

1. the body is placed at rest in the shape of the controller's first command (the controller's
   initial state commands A0 for one step and then 2*A0, a quirk of the robot; starting the body
   there avoids a whip at the first step);
2. one control step holds that pose, giving the torques the first control step reads;
3. every :meth:`SimulatedSnake.step` then reads the position, runs the controller on the last
   measured torques and advances the physics by one control step with the commanded angles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from seasnake.common.shape_control import NO_CHANGE, ShapeController
from seasnake.common.shape_params import ShapeParams
from seasnake.common.sim.peg_array import Arena
from seasnake.common.sim.world import SnakeWorld


def start_angles(params: ShapeParams | None = None) -> np.ndarray:
    """The first commanded angles of a fresh controller (no torque, no shape change).

    Depends only on the shape geometry (A0, ws0, windows), not on the admittance gains, so
    controllers with different gains or a policy start from the same pose."""
    controller = ShapeController(params, mode="policy")
    return controller.step(
        np.zeros(controller.params.n_modules), [NO_CHANGE] * controller.params.n_windows
    )


@dataclass
class ControlStep:
    """What one control step k saw and did (the fields a trial database stores)."""

    tau_ext: np.ndarray  # (N,) the measured torques step k used
    position: np.ndarray  # (3,) position when step k began (logs' frame: x, height, y)
    window_states: np.ndarray  # (W, 7) what each window saw
    shape_force: np.ndarray  # (2W,) F of step k
    angles: np.ndarray  # (N,) commanded by step k
    desired_shape: np.ndarray  # (2W,) x after step k
    phase: float  # theta after step k


class SimulatedSnake:
    """A :class:`ShapeController` driving the body of a :class:`SnakeWorld`."""

    def __init__(self, world: SnakeWorld, controller: ShapeController) -> None:
        self.world = world
        self.controller = controller
        self.tau_ext = np.zeros(controller.params.n_modules)

    def reset(self, arena: Arena) -> None:
        """Start a trial in ``arena``: controller reset, body at rest in its start pose."""
        self.controller.reset()
        pose = start_angles(self.controller.params)
        self.world.reset(arena, pose)
        self.tau_ext = self.world.step(pose)

    def observe(self) -> np.ndarray:
        """(W, 7) window states of the coming step."""
        return self.controller.window_states(self.tau_ext)

    def step(self, actions: np.ndarray | None = None) -> np.ndarray:
        """One control step (``actions`` in policy mode); returns the commanded angles."""
        angles = self.controller.step(self.tau_ext, actions)
        self.tau_ext = self.world.step(angles)
        return angles

    def record_step(self, actions: np.ndarray | None = None) -> ControlStep:
        """:meth:`step`, keeping everything a trial stores about it."""
        tau = self.tau_ext
        position = self.world.position()
        states = self.controller.window_states(tau)
        angles = self.step(actions)
        c = self.controller
        return ControlStep(
            tau_ext=tau,
            position=position,
            window_states=states,
            shape_force=c.force,
            angles=angles,
            desired_shape=c.x,
            phase=c.theta,
        )

"""The PyBullet SEA snake: geometry, limits and the sign of the measured torque."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest

from seasnake.common.shape_control import ShapeController
from seasnake.common.shape_params import ShapeParams
from seasnake.common.sim.peg_array import Arena
from seasnake.common.sim.robot import SimulatedSnake
from seasnake.common.sim.snake_body import SnakeBodySpec
from seasnake.common.sim.world import SnakeWorld, WorldSpec

BODY = SnakeBodySpec()


def open_arena(**kw: object) -> Arena:
    base = {"seed": 0, "pegs": np.zeros((0, 2)), "peg_radius": 0.02, "peg_height": 0.1}
    base.update(head_xy=(0.0, 0.0), heading=0.0)
    base.update(kw)
    return Arena(**base)  # type: ignore[arg-type]


@pytest.fixture
def world():
    with SnakeWorld() as w:
        yield w


def test_body_has_the_robots_modules_joints_and_axes(world: SnakeWorld) -> None:
    world.reset(open_arena(), np.zeros(16))
    body = world.body
    assert body is not None
    assert pb.getNumJoints(body.body_id, physicsClientId=world.client) == 16
    masses = [
        pb.getDynamicsInfo(body.body_id, link, physicsClientId=world.client)[0]
        for link in range(-1, 15)
    ]
    assert masses == pytest.approx([0.205] * 16)
    for joint in range(16):
        info = pb.getJointInfo(body.body_id, joint, physicsClientId=world.client)
        assert info[2] == pb.JOINT_REVOLUTE
        axis = np.array(info[13])
        # joint i = joint + 1: odd lateral (vertical axis), even dorsal (horizontal axis)
        expected = [0, 0, 1] if joint % 2 == 0 else [0, -1, 0]
        assert axis == pytest.approx(expected)
    # Straight on the ground: the joints are one module (6.4 cm) apart, the body lies flat.
    points = body.link_positions()
    assert np.diff(points[:16, 0]) == pytest.approx([-0.064] * 15, abs=1e-6)
    assert points[:, 2].max() == pytest.approx(BODY.radius, abs=2e-3)


def test_positive_lateral_angle_turns_left_and_negative_dorsal_lifts(world: SnakeWorld) -> None:
    angles = np.zeros(16)
    angles[0] = 0.5  # joint 1, lateral
    angles[15] = -math.pi / 2  # joint 16, dorsal: the tail cap
    world.reset(open_arena(), angles)
    points = world.body.link_positions()  # type: ignore[union-attr]
    assert points[5, 1] < 0  # body behind the head swung to -y: the head turned left of it
    assert points[16, 2] > points[15, 2] + 0.005  # tail cap raised


def test_measured_torque_follows_a_resisted_bend_and_is_limited() -> None:
    """Bend joint 3: the joint transmits a torque of the bend's sign against the load (skin,
    ground friction, a wall), which is what the series-elastic element measures; the motor never
    exceeds 7 N m, even when a wall blocks the bend."""
    command = np.zeros(16)
    command[2] = -1.2  # joint 3 swings the rest of the body to +y
    wall = np.array([[x, 0.06] for x in np.arange(-1.1, -0.1, 0.02)])
    held = {}
    for name, pegs in (("free", np.zeros((0, 2))), ("wall", wall)):
        with SnakeWorld() as world:
            world.reset(open_arena(pegs=pegs, peg_radius=0.02), np.zeros(16))
            tau = np.array([world.step(command) for _ in range(40)])
        assert np.abs(tau).max() <= BODY.max_torque + 1e-6
        held[name] = tau[-10:, 2].mean()
    assert held["free"] < -0.3
    assert held["wall"] < -0.3


def _pressed_amplitudes(press_link: int | None, steps: int = 150) -> np.ndarray:
    """Compliant control with the wave frozen in place (wT ~ 0); optionally a puck pressed with
    3 N against the outer side of the body's bend at ``press_link``. Returns the final A.

    On low-friction ground (0.15, the simulator's before its calibration against the logs), so
    that a 3-N push bends the body measurably; what is tested is the sign, not the friction."""
    params = ShapeParams(wT=1e-6)
    controller = ShapeController(params)
    with SnakeWorld(WorldSpec(ground_friction=0.15)) as world:
        snake = SimulatedSnake(world, controller)
        snake.reset(open_arena())
        if press_link is not None:
            c = world.client
            points = world.body.link_positions()[:, :2]  # type: ignore[union-attr]
            chord = (points[press_link - 1] + points[press_link + 1]) / 2
            outward = points[press_link] - chord
            outward /= np.linalg.norm(outward)
            start = points[press_link] + outward * (BODY.radius + 0.022)
            target = points[press_link] - outward * 0.3
            shape = pb.createCollisionShape(
                pb.GEOM_CYLINDER, radius=0.02, height=0.04, physicsClientId=c
            )
            puck = pb.createMultiBody(0.2, shape, -1, [*start, 0.021], physicsClientId=c)
            pb.changeDynamics(puck, -1, lateralFriction=0.0, physicsClientId=c)
            pusher = pb.createConstraint(
                puck,
                -1,
                -1,
                -1,
                pb.JOINT_POINT2POINT,
                [0, 0, 0],
                [0, 0, 0],
                [*target, 0.021],
                physicsClientId=c,
            )
            pb.changeConstraint(pusher, [*target, 0.021], maxForce=3.0, physicsClientId=c)
        for _ in range(steps):
            snake.step()
        return controller.x[:6]


def test_window_pressed_against_obstacle_reduces_amplitude() -> None:
    """The sign convention end to end, as on the robot: under compliant control, the window an
    obstacle presses on gives way (its amplitude ends lower than without the obstacle)."""
    free = _pressed_amplitudes(None)
    near_tail = _pressed_amplitudes(12)  # module 13: window 4's amplitude
    near_head = _pressed_amplitudes(2)  # module 3: windows 3 and 4
    assert free[4] - near_tail[4] > 0.08
    assert free[3] - near_head[3] > 0.04
    assert free[4] - near_head[4] > 0.04


def _coil(self_collision: bool) -> tuple[np.ndarray, float]:
    """Curl every lateral joint to 1.0 rad (8 rad of bend in all: more than a full turn, so the
    tail comes round to the head). Returns the lateral angles reached and the deepest
    penetration between two of the body's own links (m; 0 when they do not touch)."""
    spec = WorldSpec(body=SnakeBodySpec(self_collision=self_collision))
    coil = np.where(spec.body.is_lateral(), 1.0, 0.0)
    with SnakeWorld(spec) as world:
        world.reset(open_arena(), np.zeros(16))
        for _ in range(120):
            world.step(coil)
        body = world.body
        assert body is not None
        contacts = pb.getContactPoints(body.body_id, body.body_id, physicsClientId=world.client)
        depth = max([0.0, *(-contact[8] for contact in contacts)])
        return body.joint_angles()[spec.body.is_lateral()], depth


def test_modules_do_not_pass_through_each_other() -> None:
    """Commanded past a full turn, the body curls until the tail meets the head and stops there
    (no link sinks into another by more than a millimetre); without self-collision the same
    command is reached, the tail passing through the head."""
    blocked, depth = _coil(self_collision=True)
    assert blocked.min() < 0.8  # some joints could not close the coil
    assert depth < 1e-3
    passed, _ = _coil(self_collision=False)
    assert passed.min() > 0.95

"""The 16-module SEA snake as a PyBullet multibody, generated in code (no asset files).

Geometry and limits are those of the CMU SEA snake: modules 5.1 cm in diameter, 6.4 cm long,
205 g, joints limited to 7 N m. Module 1 (the head) is the base link; joint i sits at the rear end
of module i, at arc length ``s_i = i / 16`` of the body, which is where the controller's shape
function samples module i. Odd joints bend laterally (about the body's vertical axis), even joints
dorsally; joint 16 carries a short tail cap that the controller holds at -pi/2 (raised).

Sign conventions (tested in ``tests/test_sim_body.py``):

- a positive lateral angle turns the rest of the body to the left (counter-clockwise seen from
  above); a negative dorsal angle raises it;
- :meth:`SnakeBody.transmitted_torques` gives the true ``tau_ext``, what the robot's
  series-elastic elements measure (their sensors' errors are
  :mod:`seasnake.common.sim.torque_sensor`'s):
  the torque each joint transmits to hold its commanded angle against the load of the
  environment beyond it, the skin included (positive about the joint axis). A load resisting a
  bend shows as a torque of the bend's sign. The sign is the one under which the compliant
  controller gives way to obstacles: a window pressed by an obstacle reduces its amplitude (the
  test), and it is also the hardware logs' sign (``docs/sim.md``: their torques follow the
  commanded angles).
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
from pydantic import BaseModel, ConfigDict, Field


class SnakeBodySpec(BaseModel):
    """Physical constants of the body (defaults: the CMU SEA snake)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    n_modules: int = Field(default=16, ge=2, description="actuated modules (1 = head)")
    module_length: float = Field(default=0.064, gt=0, description="m")
    module_diameter: float = Field(default=0.051, gt=0, description="m")
    module_mass: float = Field(default=0.205, gt=0, description="kg")
    max_torque: float = Field(default=7.0, gt=0, description="joint torque limit, N m")
    tail_cap_length: float = Field(default=0.02, gt=0, description="m, the tether connector")
    tail_cap_mass: float = Field(default=0.03, gt=0, description="kg")
    position_gain: float = Field(
        default=0.6, gt=0, le=1, description="PyBullet position-control gain (stiffness share)"
    )
    velocity_gain: float = Field(default=1.0, ge=0, le=1, description="PyBullet velocity gain")
    joint_damping: float = Field(default=0.0, ge=0, description="passive joint damping")
    max_joint_speed: float = Field(default=6.0, gt=0, description="rad/s, the gearmotors' limit")
    sleeve_stiffness: float = Field(
        default=0.4,
        ge=0,
        description="N m/rad: the skin's bending stiffness at each lateral joint (see docs/sim.md)",
    )
    self_collision: bool = Field(
        default=True, description="modules collide with each other (not with their neighbours)"
    )

    @property
    def radius(self) -> float:
        return self.module_diameter / 2

    @property
    def length(self) -> float:
        """Length of the 16 modules (the tail cap excluded), m."""
        return self.n_modules * self.module_length

    def is_lateral(self) -> np.ndarray:
        """(N,) bool: joint i (1-based) is lateral when i is odd."""
        return (np.arange(1, self.n_modules + 1) % 2) == 1


def planar_joint_positions(spec: SnakeBodySpec, angles: np.ndarray) -> np.ndarray:
    """(N + 1, 2) ground-plane points of the head's front and the N joints in the head's frame
    (head pointing along +x, front of the head at the origin), for the lateral angles in
    ``angles`` (dorsal angles taken as 0). Used to place a start pose without touching pegs."""
    lateral = spec.is_lateral()
    points = np.zeros((spec.n_modules + 1, 2))
    heading = 0.0
    for i in range(spec.n_modules):
        points[i + 1] = points[i] - spec.module_length * np.array(
            [math.cos(heading), math.sin(heading)]
        )
        if lateral[i]:
            heading += float(angles[i])
    return points


class SnakeBody:
    """A snake multibody in one PyBullet client: build, pose, command, measure."""

    def __init__(self, client: int, spec: SnakeBodySpec | None = None) -> None:
        self.client = client
        self.spec = spec if spec is not None else SnakeBodySpec()
        self.body_id = self._build()
        self.joints = list(range(self.spec.n_modules))
        masses = [self.spec.module_mass] * self.spec.n_modules + [self.spec.tail_cap_mass]
        self._masses = np.array(masses)
        self._total_mass = self._masses.sum()
        self._link_indices = [-1, *self.joints]
        # the skin's bending stiffness per joint (lateral joints only), N m/rad
        self._skin_stiffness = np.where(self.spec.is_lateral(), self.spec.sleeve_stiffness, 0.0)
        self._skin_list = self._skin_stiffness.tolist()
        self._angles_now: tuple[float, ...] = (0.0,) * self.spec.n_modules

    def _build(self) -> int:
        s = self.spec
        c = self.client
        along_x = pb.getQuaternionFromEuler([0, math.pi / 2, 0])
        length = s.module_length
        base_shape = pb.createCollisionShape(
            pb.GEOM_CYLINDER,
            radius=s.radius,
            height=length,
            collisionFrameOrientation=along_x,
            physicsClientId=c,
        )
        base_visual = pb.createVisualShape(
            pb.GEOM_CYLINDER,
            radius=s.radius,
            length=length,
            visualFrameOrientation=along_x,
            rgbaColor=[0.85, 0.35, 0.1, 1],
            physicsClientId=c,
        )
        module_shape = pb.createCollisionShape(
            pb.GEOM_CYLINDER,
            radius=s.radius,
            height=length,
            collisionFramePosition=[-length / 2, 0, 0],
            collisionFrameOrientation=along_x,
            physicsClientId=c,
        )
        module_visuals = [
            pb.createVisualShape(
                pb.GEOM_CYLINDER,
                radius=s.radius,
                length=length,
                visualFramePosition=[-length / 2, 0, 0],
                visualFrameOrientation=along_x,
                rgbaColor=color,
                physicsClientId=c,
            )
            for color in ([0.95, 0.6, 0.1, 1], [0.85, 0.35, 0.1, 1])
        ]
        cap = s.tail_cap_length
        cap_shape = pb.createCollisionShape(
            pb.GEOM_CYLINDER,
            radius=s.radius * 0.6,
            height=cap,
            collisionFramePosition=[-cap / 2, 0, 0],
            collisionFrameOrientation=along_x,
            physicsClientId=c,
        )
        n = s.n_modules
        lateral = s.is_lateral()
        # Link k (k = 0..n-1) hangs on joint k+1, at the rear end of module k+1.
        link_masses = [s.module_mass] * (n - 1) + [s.tail_cap_mass]
        shapes = [module_shape] * (n - 1) + [cap_shape]
        visuals = [module_visuals[k % 2] for k in range(n - 1)] + [-1]
        positions = [[-length / 2, 0, 0]] + [[-length, 0, 0]] * (n - 1)
        inertial = [[-length / 2, 0, 0]] * (n - 1) + [[-cap / 2, 0, 0]]
        axes = [[0, 0, 1] if lateral[k] else [0, -1, 0] for k in range(n)]
        body = pb.createMultiBody(
            baseMass=s.module_mass,
            baseCollisionShapeIndex=base_shape,
            baseVisualShapeIndex=base_visual,
            basePosition=[0, 0, s.radius],
            linkMasses=link_masses,
            linkCollisionShapeIndices=shapes,
            linkVisualShapeIndices=visuals,
            linkPositions=positions,
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=inertial,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=list(range(n)),
            linkJointTypes=[pb.JOINT_REVOLUTE] * n,
            linkJointAxis=axes,
            flags=(
                pb.URDF_USE_SELF_COLLISION | pb.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
                if s.self_collision
                else 0
            ),
            physicsClientId=c,
        )
        for joint in range(n):
            # Free the joints of PyBullet's default velocity motors; position control follows.
            pb.setJointMotorControl2(body, joint, pb.VELOCITY_CONTROL, force=0, physicsClientId=c)
            pb.changeDynamics(
                body,
                joint,
                jointDamping=s.joint_damping,
                linearDamping=0.0,
                angularDamping=0.0,
                physicsClientId=c,
            )
        pb.changeDynamics(
            body,
            -1,
            linearDamping=0.0,
            angularDamping=0.0,
            physicsClientId=c,
        )
        return body

    # ------------------------------------------------------------------ pose

    def set_friction(self, lateral: float, anisotropy: tuple[float, float, float]) -> None:
        """Friction coefficient of every link (the ground's is 1, so this is the pair's) and the
        per-axis scale in the link frame (x along the body)."""
        for link in self._link_indices:
            pb.changeDynamics(
                self.body_id,
                link,
                lateralFriction=lateral,
                anisotropicFriction=list(anisotropy),
                rollingFriction=0.0,
                spinningFriction=0.0,
                restitution=0.0,
                physicsClientId=self.client,
            )

    def reset_pose(self, head_xy: tuple[float, float], heading: float, angles: np.ndarray) -> None:
        """Place the body at rest: head module centred at ``head_xy`` pointing at ``heading``
        (rad, from +x), lying on the ground, joints at ``angles``."""
        c = self.client
        orientation = pb.getQuaternionFromEuler([0, 0, heading])
        pb.resetBasePositionAndOrientation(
            self.body_id,
            [head_xy[0], head_xy[1], self.spec.radius + 1e-4],
            orientation,
            physicsClientId=c,
        )
        pb.resetBaseVelocity(self.body_id, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        for joint, angle in zip(self.joints, angles, strict=True):
            pb.resetJointState(self.body_id, joint, float(angle), 0.0, physicsClientId=c)
        self._angles_now = tuple(float(a) for a in angles)
        self.command(angles)

    # -------------------------------------------------------------- control

    def command(self, angles: np.ndarray) -> None:
        """Position-control every joint to ``angles`` (speed-limited; torque-limited to what the
        motor has left after holding the skin's bend, ``max_torque - k |angle|``)."""
        s = self.spec
        body, client, control = self.body_id, self.client, pb.setJointMotorControl2
        mode, gain, damping, speed = (
            pb.POSITION_CONTROL,
            s.position_gain,
            s.velocity_gain,
            s.max_joint_speed,
        )
        # 16 calls per control step: positional arguments parse faster than keywords
        for joint, angle, stiffness in zip(self.joints, angles, self._skin_list, strict=True):
            angle = float(angle)
            force = s.max_torque - stiffness * abs(angle)
            control(body, joint, mode, angle, 0.0, force, gain, damping, speed, client)

    def motor_torques(self) -> tuple[float, ...]:
        """The motors' torques after a physics step (N floats; plain tuples, not arrays: this
        runs every physics sub-step). Also keeps the joint angles for the skin's share."""
        states = pb.getJointStates(self.body_id, self.joints, physicsClientId=self.client)
        self._angles_now, _, _, torques = zip(*states, strict=True)
        return torques

    def transmitted_torques(self, motor_torques: np.ndarray) -> np.ndarray:
        """(N,) the true ``tau_ext`` (see the module doc): the motors' torques (over the step)
        plus the skin's ``k q`` at the last reading (the motor holds the skin's bend too),
        within the joints' limit."""
        measured = np.add(motor_torques, np.multiply(self._skin_stiffness, self._angles_now))
        return np.clip(measured, -self.spec.max_torque, self.spec.max_torque, out=measured)

    def joint_angles(self) -> np.ndarray:
        states = pb.getJointStates(self.body_id, self.joints, physicsClientId=self.client)
        return np.array([state[0] for state in states])

    # ----------------------------------------------------------- kinematics

    def link_positions(self) -> np.ndarray:
        """(N + 1, 3) centres of mass of the head and every following link (world, z up)."""
        c = self.client
        base, _ = pb.getBasePositionAndOrientation(self.body_id, physicsClientId=c)
        links = pb.getLinkStates(self.body_id, self.joints, physicsClientId=c)
        return np.array([base, *(state[0] for state in links)])

    def centre_of_mass(self) -> np.ndarray:
        """(3,) world position of the body's centre of mass (z up)."""
        return self._masses @ self.link_positions() / self._total_mass

    def kinetic_energy(self) -> float:
        """Translational kinetic energy of the links' centres of mass, J (rotation ignored:
        a cheap check that nothing speeds up on its own)."""
        c = self.client
        base_velocity, _ = pb.getBaseVelocity(self.body_id, physicsClientId=c)
        links = pb.getLinkStates(
            self.body_id, self.joints, computeLinkVelocity=True, physicsClientId=c
        )
        velocities = np.array([base_velocity, *(state[6] for state in links)])
        return 0.5 * float(self._masses @ (velocities**2).sum(axis=1))

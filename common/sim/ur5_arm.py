"""A UR5-like 6-joint arm in PyBullet, generated in code from UR5's published DH parameters.

The seed's URDF is not available, so the arm is built from the standard (distal) DH table of the
UR5 (d1 0.089159, a2 -0.425, a3 -0.39225, d4 0.10915, d5 0.09465, d6 0.0823 m; alpha
pi/2, 0, 0, pi/2, -pi/2, 0). Each DH frame becomes one PyBullet link whose revolute joint turns
about the parent frame's z axis, so PyBullet's link frames *are* the DH frames and
:func:`dh_forward` (plain numpy) must agree with them (a test checks it).

Modelled: the kinematic chain, capsule links along each DH offset (for contacts with the
ground), UR5's link masses, joint limits chosen for a tabletop task. Not modelled: the real
link shapes and inertias, gearbox friction, the controller's trajectory generator; joints 5 and 6
(wrist 2, wrist 3) are held at fixed angles because the tracking task controls only base pan,
shoulder lift, elbow and wrist 1 (joint 6 does not move the flange's position at all).

Two ways to move it: ``dynamics="kinematic"`` (default) sets the joints to their targets (an
industrial arm's position servo tracks 0.5 rad steps far faster than a learning step; this keeps
millions of training steps affordable), ``dynamics="motors"`` drives position-controlled motors
with UR5's torque limits through ``substeps`` physics steps under gravity.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import pybullet as pb
from pydantic import BaseModel, ConfigDict, Field

#: UR5's DH table, one row per joint: (d, a, alpha), metres and radians.
UR5_DH: tuple[tuple[float, float, float], ...] = (
    (0.089159, 0.0, math.pi / 2),
    (0.0, -0.425, 0.0),
    (0.0, -0.39225, 0.0),
    (0.10915, 0.0, math.pi / 2),
    (0.09465, 0.0, -math.pi / 2),
    (0.0823, 0.0, 0.0),
)
#: UR5's link masses (kg) and joint torque limits (N m), from its published specification.
UR5_MASSES = (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879)
UR5_MAX_TORQUES = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
#: Joints the tracking task moves: base pan, shoulder lift, elbow, wrist 1.
CONTROLLED_JOINTS = (0, 1, 2, 3)
#: DH frames whose origins the observation reports (elbow, wrist 1, wrist 2, wrist 3, flange):
#: frame 1 (the shoulder) never moves, so it carries no information.
TRACKED_FRAMES = (2, 3, 4, 5, 6)


class ArmSpec(BaseModel):
    """Geometry, limits and physics of the arm."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    lower_limits: tuple[float, float, float, float] = Field(
        default=(-math.pi, -math.pi, -2.8, -math.pi),
        description="controlled joints' lower limits, rad (shoulder in [-pi, 0]: above the table)",
    )
    upper_limits: tuple[float, float, float, float] = Field(
        default=(math.pi, 0.0, 2.8, math.pi), description="controlled joints' upper limits, rad"
    )
    home: tuple[float, float, float, float] = Field(
        default=(0.0, -math.pi / 2, math.pi / 2, -math.pi / 2),
        description="the controlled joints at reset, rad (upper arm up, forearm forward)",
    )
    fixed_wrist: tuple[float, float] = Field(
        default=(math.pi / 2, 0.0), description="wrist 2 and wrist 3, held fixed, rad"
    )
    link_radius: float = Field(default=0.04, gt=0, le=0.2)
    dynamics: Literal["kinematic", "motors"] = "kinematic"
    substeps: int = Field(default=24, ge=1, le=480, description="physics steps per action")
    physics_hz: float = Field(default=240.0, gt=0)


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """The 4x4 distal DH transform Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_forward(q: np.ndarray) -> np.ndarray:
    """Origins of DH frames 0..6 for joint angles ``q`` (6,), shape (7, 3), in the base frame."""
    frame = np.eye(4)
    origins = [frame[:3, 3].copy()]
    for theta, (d, a, alpha) in zip(q, UR5_DH, strict=True):
        frame = frame @ dh_transform(float(theta), d, a, alpha)
        origins.append(frame[:3, 3].copy())
    return np.array(origins)


def _offset_pose(d: float, a: float, alpha: float) -> tuple[list[float], list[float]]:
    """The fixed part Tz(d) Tx(a) Rx(alpha) of a DH row as (position, quaternion)."""
    return [a, 0.0, d], list(pb.getQuaternionFromEuler([alpha, 0.0, 0.0]))


class UR5Arm:
    """The arm in one PyBullet client: build, reset, move by joint targets, read points."""

    def __init__(self, client: int, spec: ArmSpec | None = None) -> None:
        self.client = client
        self.spec = spec if spec is not None else ArmSpec()
        self.lower = np.array(self.spec.lower_limits)
        self.upper = np.array(self.spec.upper_limits)
        self.body = self._build()
        self._q = np.zeros(6)

    def _build(self) -> int:
        """Base at the origin; PyBullet link k (0..5) carries joint k+1, which turns about the z
        axis of DH frame k: link k's frame sits at DH row k's fixed offset Tz(d) Tx(a) Rx(alpha)
        from link k-1's frame (link 0 at the base), and link k's capsule spans row k+1's offset,
        from frame k to frame k+1."""
        c, r = self.client, self.spec.link_radius
        positions, orientations, collisions, masses = [], [], [], []
        for i in range(6):
            if i == 0:
                pos, orn = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]
            else:
                pos, orn = _offset_pose(*UR5_DH[i - 1])
            positions.append(pos)
            orientations.append(orn)
            collisions.append(self._segment_shape(*UR5_DH[i], radius=r))
            masses.append(UR5_MASSES[i])
        base = pb.createCollisionShape(
            pb.GEOM_CYLINDER, radius=0.06, height=0.05, physicsClientId=c
        )
        body = pb.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=base,
            basePosition=[0.0, 0.0, 0.0],
            linkMasses=masses,
            linkCollisionShapeIndices=collisions,
            linkVisualShapeIndices=[-1] * 6,
            linkPositions=positions,
            linkOrientations=orientations,
            linkInertialFramePositions=[[0.0, 0.0, 0.0]] * 6,
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * 6,
            linkParentIndices=list(range(6)),
            linkJointTypes=[pb.JOINT_REVOLUTE] * 6,
            linkJointAxis=[[0.0, 0.0, 1.0]] * 6,
            physicsClientId=c,
        )
        for j in range(6):
            pb.changeDynamics(body, j, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        return body

    def _segment_shape(self, d: float, a: float, alpha: float, radius: float) -> int:
        """A capsule from the link's frame toward the next frame's origin (its DH offset), in
        the link frame of the *next* joint's parent (this link): the segment d along z then a
        along x is drawn as one capsule on its longer leg."""
        c = self.client
        if abs(a) >= abs(d):
            length, centre = abs(a), [a / 2, 0.0, d]
            orn = pb.getQuaternionFromEuler([0.0, math.pi / 2, 0.0])
        else:
            length, centre = abs(d), [0.0, 0.0, d / 2]
            orn = [0.0, 0.0, 0.0, 1.0]
        return pb.createCollisionShape(
            pb.GEOM_CAPSULE,
            radius=radius,
            height=max(length - 2 * radius, 1e-3),
            collisionFramePosition=centre,
            collisionFrameOrientation=orn,
            physicsClientId=c,
        )

    # ---- state ----------------------------------------------------------------------------

    def full_angles(self, controlled: np.ndarray) -> np.ndarray:
        """All 6 joint angles from the 4 controlled ones and the fixed wrist."""
        return np.concatenate([np.asarray(controlled, dtype=np.float64), self.spec.fixed_wrist])

    def reset(self, controlled: np.ndarray) -> None:
        self._q = self.full_angles(np.clip(controlled, self.lower, self.upper))
        for j, angle in enumerate(self._q):
            pb.resetJointState(self.body, j, float(angle), 0.0, physicsClientId=self.client)
        if self.spec.dynamics == "motors":
            self._command(self._q)

    def _command(self, q: np.ndarray) -> None:
        pb.setJointMotorControlArray(
            self.body,
            list(range(6)),
            pb.POSITION_CONTROL,
            targetPositions=[float(x) for x in q],
            forces=list(UR5_MAX_TORQUES),
            physicsClientId=self.client,
        )

    def move(self, targets: np.ndarray) -> None:
        """Move the controlled joints toward ``targets`` (clipped to the limits)."""
        q = self.full_angles(np.clip(targets, self.lower, self.upper))
        if self.spec.dynamics == "kinematic":
            self._q = q
            for j in CONTROLLED_JOINTS:
                pb.resetJointState(self.body, j, float(q[j]), 0.0, physicsClientId=self.client)
            return
        self._command(q)
        for _ in range(self.spec.substeps):
            pb.stepSimulation(physicsClientId=self.client)
        self._q = np.array(
            [s[0] for s in pb.getJointStates(self.body, range(6), physicsClientId=self.client)]
        )

    def controlled_angles(self) -> np.ndarray:
        return self._q[list(CONTROLLED_JOINTS)].copy()

    def frame_origins(self) -> np.ndarray:
        """World positions of DH frames 1..6, shape (6, 3).

        PyBullet link k's frame is DH frame k turned by joint k+1, so links 1..5 give frames
        1..5 and the flange (frame 6) is DH row 6's offset from link 5's frame.
        """
        states = pb.getLinkStates(
            self.body, list(range(6)), computeForwardKinematics=True, physicsClientId=self.client
        )
        origins = np.array([s[4] for s in states[1:]])
        d6, a6, _ = UR5_DH[5]
        rotation = np.array(pb.getMatrixFromQuaternion(states[5][5])).reshape(3, 3)
        flange = origins[4] + rotation @ np.array([a6, 0.0, d6])
        return np.vstack([origins, flange])

    def tracked_points(self) -> np.ndarray:
        """The observation's 5 points along the arm (elbow .. flange), shape (5, 3)."""
        return self.frame_origins()[[f - 1 for f in TRACKED_FRAMES]]

    def end_effector(self) -> np.ndarray:
        return self.frame_origins()[5]


def new_client(spec: ArmSpec) -> int:
    """A DIRECT PyBullet client with the arm's physics settings (no ground: the workspace is
    kept above the table by the shoulder's limits and the goal sampler)."""
    client = pb.connect(pb.DIRECT)
    pb.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
    pb.setTimeStep(1.0 / spec.physics_hz, physicsClientId=client)
    return client

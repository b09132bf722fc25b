"""A planar snake of equal links on the ground, generated in code (PyBullet, no asset files).

The joint-level snake of "Locomotion Control Framework for Snake-like Robot using Deep
Reinforcement Learning": ``n_links`` (10) equal box links joined by ``n_links - 1`` (9) revolute
joints about the vertical axis, position-controlled, lying on a flat ground. The ground friction
is anisotropic Coulomb friction, the usual model of a snake's skin (or passive wheels): a link
slides easily along its own axis (tangential coefficient ``mu_t``) and hard sideways (normal
coefficient ``mu_n > mu_t``), which is what lets lateral undulation push the body forward.

PyBullet models this with a link's ``anisotropicFriction``, a per-axis scale of its friction in
the link's frame: the links' friction is ``mu_n`` (the ground's is 1, PyBullet multiplies the
pair's), scaled by ``mu_t / mu_n`` along the link's x axis (along the body). The test
``tests/test_snake_target.py`` measures both coefficients by sliding a link.

Frames: PyBullet's, z up; the head (link 0, the base) points along +x at reset; joint angles are
positive counter-clockwise seen from above.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
from pydantic import BaseModel, ConfigDict, Field


class PlanarSnakeSpec(BaseModel):
    """Physical constants of the planar snake and of its simulation."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    n_links: int = Field(default=10, ge=2, le=64, description="equal links (joints: n_links-1)")
    link_length: float = Field(default=0.1, gt=0, description="m")
    link_width: float = Field(default=0.04, gt=0, description="m")
    link_height: float = Field(default=0.03, gt=0, description="m")
    link_mass: float = Field(default=0.2, gt=0, description="kg")
    mu_t: float = Field(default=0.1, ge=0, description="tangential friction (along a link)")
    mu_n: float = Field(default=1.0, gt=0, description="normal friction (across a link)")
    max_torque: float = Field(default=3.0, gt=0, description="joint torque limit, N m")
    max_joint_speed: float = Field(
        default=5.0, gt=0, description="rad/s, the servos' speed limit (position control)"
    )
    joint_limit: float = Field(default=math.pi / 2, gt=0, le=math.pi, description="rad")
    position_gain: float = Field(default=0.3, gt=0, le=1, description="PyBullet position gain")
    velocity_gain: float = Field(default=1.0, ge=0, le=1, description="PyBullet velocity gain")
    control_dt: float = Field(default=0.05, gt=0, description="s, one env step")
    substeps: int = Field(default=10, ge=1, le=100, description="physics steps per env step")
    solver_iterations: int = Field(default=20, ge=1, le=500)
    gravity: float = Field(default=9.81, ge=0)

    @property
    def n_joints(self) -> int:
        return self.n_links - 1

    @property
    def physics_dt(self) -> float:
        return self.control_dt / self.substeps

    @property
    def body_length(self) -> float:
        return self.n_links * self.link_length

    def anisotropy(self) -> list[float]:
        """The per-axis friction scale in a link's frame (x along the body)."""
        return [self.mu_t / self.mu_n, 1.0, 1.0]


class PlanarSnakeSim:
    """One PyBullet DIRECT client holding the ground, the snake, obstacles and a target marker.

    :meth:`reset` rebuilds everything from scratch (a fresh world each episode, so an episode
    depends only on its layout and commands); :meth:`step` holds the joint targets for one
    control step.
    """

    def __init__(self, spec: PlanarSnakeSpec | None = None) -> None:
        self.spec = spec if spec is not None else PlanarSnakeSpec()
        self.client = pb.connect(pb.DIRECT)
        if self.client < 0:
            raise RuntimeError("could not start a PyBullet DIRECT client")
        self.body_id = -1
        self.target_id = -1
        self.obstacle_ids: list[int] = []
        self.joints = list(range(self.spec.n_joints))

    # ------------------------------------------------------------ lifecycle

    def close(self) -> None:
        if self.client >= 0:
            pb.disconnect(physicsClientId=self.client)
            self.client = -1

    def __del__(self) -> None:
        if getattr(self, "client", -1) >= 0 and pb is not None:
            self.close()

    def reset(
        self,
        angles: np.ndarray,
        target_xy: tuple[float, float],
        obstacles: list[tuple[float, float, float]] | None = None,
    ) -> None:
        """Rebuild the world: head at the origin facing +x with ``angles``, a target marker at
        ``target_xy`` and cylinder obstacles ``(x, y, radius)``."""
        s, c = self.spec, self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -s.gravity, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=s.physics_dt,
            numSolverIterations=s.solver_iterations,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        self._build_ground()
        self.body_id = self._build_snake()
        self.target_id = self._build_target(target_xy)
        self.obstacle_ids = [self._build_obstacle(*o) for o in obstacles or []]
        self._place(np.asarray(angles, dtype=float))

    def _build_ground(self) -> None:
        c = self.client
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        visual = pb.createVisualShape(
            pb.GEOM_BOX,
            halfExtents=[30, 30, 0.001],
            rgbaColor=[0.8, 0.8, 0.78, 1],
            physicsClientId=c,
        )
        ground = pb.createMultiBody(0, plane, visual, [0, 0, 0], physicsClientId=c)
        pb.changeDynamics(ground, -1, lateralFriction=1.0, restitution=0.0, physicsClientId=c)

    def _build_snake(self) -> int:
        s, c = self.spec, self.client
        half = [s.link_length / 2, s.link_width / 2, s.link_height / 2]
        head_shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        head_visual = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.9, 0.3, 0.1, 1], physicsClientId=c
        )
        # a child link's frame sits at its joint (its front end); the box hangs behind it
        behind = [-s.link_length / 2, 0, 0]
        link_shape = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=half, collisionFramePosition=behind, physicsClientId=c
        )
        link_visuals = [
            pb.createVisualShape(
                pb.GEOM_BOX,
                halfExtents=half,
                visualFramePosition=behind,
                rgbaColor=color,
                physicsClientId=c,
            )
            for color in ([0.95, 0.75, 0.2, 1], [0.2, 0.5, 0.8, 1])
        ]
        n = s.n_joints
        body = pb.createMultiBody(
            baseMass=s.link_mass,
            baseCollisionShapeIndex=head_shape,
            baseVisualShapeIndex=head_visual,
            basePosition=[0, 0, s.link_height / 2],
            linkMasses=[s.link_mass] * n,
            linkCollisionShapeIndices=[link_shape] * n,
            linkVisualShapeIndices=[link_visuals[k % 2] for k in range(n)],
            linkPositions=[[-s.link_length / 2, 0, 0]] + [[-s.link_length, 0, 0]] * (n - 1),
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[behind] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=list(range(n)),
            linkJointTypes=[pb.JOINT_REVOLUTE] * n,
            linkJointAxis=[[0, 0, 1]] * n,
            physicsClientId=c,
        )
        for link in [-1, *self.joints]:
            pb.changeDynamics(
                body,
                link,
                lateralFriction=s.mu_n,
                anisotropicFriction=s.anisotropy(),
                rollingFriction=0.0,
                spinningFriction=0.0,
                restitution=0.0,
                linearDamping=0.0,
                angularDamping=0.0,
                jointLowerLimit=-s.joint_limit,
                jointUpperLimit=s.joint_limit,
                physicsClientId=c,
            )
        for joint in self.joints:  # free of PyBullet's default velocity motors
            pb.setJointMotorControl2(body, joint, pb.VELOCITY_CONTROL, force=0, physicsClientId=c)
        return body

    def _build_target(self, xy: tuple[float, float]) -> int:
        """A visual-only red ball (seen by the head camera, touched by nothing)."""
        c = self.client
        visual = pb.createVisualShape(
            pb.GEOM_SPHERE, radius=0.08, rgbaColor=[0.9, 0.05, 0.05, 1], physicsClientId=c
        )
        return pb.createMultiBody(
            0, -1, visual, [float(xy[0]), float(xy[1]), 0.08], physicsClientId=c
        )

    def _build_obstacle(self, x: float, y: float, radius: float) -> int:
        c = self.client
        height = 0.1
        shape = pb.createCollisionShape(
            pb.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=c
        )
        visual = pb.createVisualShape(
            pb.GEOM_CYLINDER,
            radius=radius,
            length=height,
            rgbaColor=[0.2, 0.6, 0.2, 1],
            physicsClientId=c,
        )
        peg = pb.createMultiBody(0, shape, visual, [x, y, height / 2], physicsClientId=c)
        pb.changeDynamics(peg, -1, lateralFriction=0.3, restitution=0.0, physicsClientId=c)
        return peg

    def _place(self, angles: np.ndarray) -> None:
        c = self.client
        for joint, angle in zip(self.joints, angles, strict=True):
            pb.resetJointState(self.body_id, joint, float(angle), 0.0, physicsClientId=c)
        self.command(angles)

    # ----------------------------------------------------------------- step

    def command(self, angles: np.ndarray) -> None:
        """Set the joints' position targets (clipped to the joint limits)."""
        s = self.spec
        targets = np.clip(np.asarray(angles, dtype=float), -s.joint_limit, s.joint_limit)
        for joint, target in zip(self.joints, targets.tolist(), strict=True):
            pb.setJointMotorControl2(
                self.body_id,
                joint,
                pb.POSITION_CONTROL,
                targetPosition=target,
                force=s.max_torque,
                positionGain=s.position_gain,
                velocityGain=s.velocity_gain,
                maxVelocity=s.max_joint_speed,
                physicsClientId=self.client,
            )

    def step(self, angles: np.ndarray) -> None:
        """Hold ``angles`` as targets for one control step (``substeps`` physics steps)."""
        self.command(angles)
        for _ in range(self.spec.substeps):
            pb.stepSimulation(physicsClientId=self.client)

    # --------------------------------------------------------------- queries

    def joint_states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint angles (rad), velocities (rad/s) and applied motor torques (N m), each (n,)."""
        states = pb.getJointStates(self.body_id, self.joints, physicsClientId=self.client)
        arr = np.array([(p, v, t) for p, v, _, t in states], dtype=np.float64)
        return arr[:, 0], arr[:, 1], arr[:, 2]

    def head_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Head centre (3,) and orientation quaternion (4,)."""
        pos, orn = pb.getBasePositionAndOrientation(self.body_id, physicsClientId=self.client)
        return np.asarray(pos), np.asarray(orn)

    def head_velocity(self) -> np.ndarray:
        """Head linear velocity (3,), m/s."""
        lin, _ = pb.getBaseVelocity(self.body_id, physicsClientId=self.client)
        return np.asarray(lin)

    def head_heading(self) -> float:
        """Yaw of the head link, rad (0 = +x)."""
        _, orn = self.head_pose()
        return float(pb.getEulerFromQuaternion(orn.tolist())[2])

    def camera_image(self, size: int = 32, fov_deg: float = 90.0) -> np.ndarray:
        """(size, size, 3) uint8: what a camera at the head's front sees looking ahead."""
        s, c = self.spec, self.client
        pos, _ = self.head_pose()
        yaw = self.head_heading()
        forward = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        eye = pos + forward * (s.link_length / 2 + 0.005)
        eye[2] = s.link_height + 0.02
        view = pb.computeViewMatrix(
            cameraEyePosition=eye.tolist(),
            cameraTargetPosition=(eye + forward).tolist(),
            cameraUpVector=[0, 0, 1],
            physicsClientId=c,
        )
        projection = pb.computeProjectionMatrixFOV(
            fov=fov_deg, aspect=1.0, nearVal=0.01, farVal=20.0, physicsClientId=c
        )
        _, _, rgba, _, _ = pb.getCameraImage(
            size,
            size,
            viewMatrix=view,
            projectionMatrix=projection,
            renderer=pb.ER_TINY_RENDERER,
            shadow=0,
            physicsClientId=c,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3].copy()

    def render_top_view(self, width: int = 320, height: int = 240, span: float = 3.0) -> np.ndarray:
        """(height, width, 3) uint8 view from above, ``span`` m wide, centred on the head."""
        c = self.client
        pos, _ = self.head_pose()
        altitude = 20.0
        view = pb.computeViewMatrix(
            cameraEyePosition=[float(pos[0]), float(pos[1]), altitude],
            cameraTargetPosition=[float(pos[0]), float(pos[1]), 0.0],
            cameraUpVector=[0, 1, 0],
            physicsClientId=c,
        )
        fov = math.degrees(2 * math.atan((span * height / width) / 2 / altitude))
        projection = pb.computeProjectionMatrixFOV(
            fov=fov,
            aspect=width / height,
            nearVal=altitude - 1,
            farVal=altitude + 1,
            physicsClientId=c,
        )
        _, _, rgba, _, _ = pb.getCameraImage(
            width,
            height,
            viewMatrix=view,
            projectionMatrix=projection,
            renderer=pb.ER_TINY_RENDERER,
            shadow=0,
            physicsClientId=c,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

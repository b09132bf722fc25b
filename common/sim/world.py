"""The simulated world of one trial: a PyBullet client (DIRECT), the ground, pegs and the snake.

One control step of the robot (dt = pi/160 s) is ``substeps`` physics steps with the joints
position-controlled to the commanded angles. The returned ``tau_ext`` is what the robot's torque
sensors (:class:`~seasnake.common.sim.torque_sensor.TorqueSensor`: filter, offsets, drift and noise,
seeded by the arena's seed) read of the torque each joint transmitted over the step
(:meth:`SnakeBody.transmitted_torques`, kept as ``true_torques``): the motor's torque averaged
over the sub-steps (PyBullet's velocity-level motor swings by several N m within a step; its mean
is the load) plus the skin's. Each :meth:`SnakeWorld.reset` rebuilds the simulation from
scratch, so a trial's outcome depends only on its arena and commands, never on what ran before
in the process.

Positions follow the hardware logs' convention: ``(x, height, y)``, the ground plane being
coordinates 0 and 2 (PyBullet's z-up world is converted at this boundary).
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
from pydantic import BaseModel, ConfigDict, Field

from seasnake.common.sim.peg_array import Arena
from seasnake.common.sim.snake_body import SnakeBody, SnakeBodySpec
from seasnake.common.sim.torque_sensor import TorqueSensor, TorqueSensorSpec

#: Control period of the robot, s (shape-control.md's dt).
CONTROL_DT = math.pi / 160


class WorldSpec(BaseModel):
    """Physics settings of the simulated world."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    body: SnakeBodySpec = Field(default_factory=SnakeBodySpec)
    control_dt: float = Field(default=CONTROL_DT, gt=0)
    substeps: int = Field(default=8, ge=1, le=64, description="physics steps per control step")
    solver_iterations: int = Field(default=30, ge=1, le=500)
    gravity: float = Field(default=9.81, ge=0)
    ground_friction: float = Field(
        default=0.35,
        ge=0,
        le=2,
        description="body-ground friction coefficient (the sleeve); calibrated, docs/sim.md",
    )
    anisotropy: tuple[float, float, float] = Field(
        default=(1.0, 1.0, 1.0),
        description="friction scale along the module's (axis, side, up); (1, 1, 1) = isotropic",
    )
    peg_friction: float = Field(
        default=0.4, ge=0, le=2, description="body-peg friction; calibrated, docs/sim.md"
    )
    sensor: TorqueSensorSpec = Field(
        default_factory=TorqueSensorSpec,
        description="the torque sensors' errors (TorqueSensorSpec.ideal(): true torques)",
    )

    @property
    def physics_dt(self) -> float:
        return self.control_dt / self.substeps


def to_log_frame(xyz: np.ndarray) -> np.ndarray:
    """PyBullet (x, y, z up) -> the logs' (x, height, y)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    return xyz[..., [0, 2, 1]]


class SnakeWorld:
    """Owns one PyBullet client; :meth:`reset` builds an arena, :meth:`step` advances it."""

    def __init__(self, spec: WorldSpec | None = None) -> None:
        self.spec = spec if spec is not None else WorldSpec()
        self.client = pb.connect(pb.DIRECT)
        if self.client < 0:
            raise RuntimeError("could not start a PyBullet DIRECT client")
        self.body: SnakeBody | None = None
        self.arena: Arena | None = None
        self.peg_ids: list[int] = []
        self.physics_steps = 0
        body = self.spec.body
        self.sensor = TorqueSensor(self.spec.sensor, body.n_modules, body.is_lateral())
        #: (N,) the joints' true torques at the end of the last step (before the sensors)
        self.true_torques = np.zeros(body.n_modules)

    # ------------------------------------------------------------ lifecycle

    def close(self) -> None:
        if self.client >= 0:
            pb.disconnect(physicsClientId=self.client)
            self.client = -1

    def __enter__(self) -> SnakeWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        # A world dropped without close() must not leak its physics server.
        if getattr(self, "client", -1) >= 0 and pb is not None:
            self.close()

    def reset(self, arena: Arena, angles: np.ndarray) -> None:
        """Rebuild the world for ``arena`` with the body resting in the shape ``angles``."""
        spec = self.spec
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -spec.gravity, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=spec.physics_dt,
            numSolverIterations=spec.solver_iterations,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        self._build_ground()
        self.peg_ids = self._build_pegs(arena)
        self.body = SnakeBody(c, spec.body)
        self.body.set_friction(1.0, spec.anisotropy)
        self.body.reset_pose(arena.head_xy, arena.heading, angles)
        self.arena = arena
        self.physics_steps = 0
        self.sensor.reset(arena.seed)
        self.true_torques = np.zeros(spec.body.n_modules)

    def _build_ground(self) -> None:
        c = self.client
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        visual = pb.createVisualShape(
            pb.GEOM_BOX,
            halfExtents=[20, 20, 0.001],
            rgbaColor=[0.93, 0.93, 0.9, 1],
            physicsClientId=c,
        )
        ground = pb.createMultiBody(0, plane, visual, [0, 0, 0], physicsClientId=c)
        pb.changeDynamics(
            ground,
            -1,
            lateralFriction=self.spec.ground_friction,
            restitution=0.0,
            physicsClientId=c,
        )

    def _build_pegs(self, arena: Arena) -> list[int]:
        c = self.client
        if len(arena.pegs) == 0:
            return []
        shape = pb.createCollisionShape(
            pb.GEOM_CYLINDER,
            radius=arena.peg_radius,
            height=arena.peg_height,
            physicsClientId=c,
        )
        visual = pb.createVisualShape(
            pb.GEOM_CYLINDER,
            radius=arena.peg_radius,
            length=arena.peg_height,
            rgbaColor=[0.25, 0.3, 0.4, 1],
            physicsClientId=c,
        )
        ids = []
        for x, y in arena.pegs:
            peg = pb.createMultiBody(
                0, shape, visual, [float(x), float(y), arena.peg_height / 2], physicsClientId=c
            )
            pb.changeDynamics(
                peg,
                -1,
                lateralFriction=self.spec.peg_friction,
                restitution=0.0,
                physicsClientId=c,
            )
            ids.append(peg)
        return ids

    # ----------------------------------------------------------------- step

    def step(self, angles: np.ndarray) -> np.ndarray:
        """Command ``angles`` for one control step; return the sensors' ``tau_ext`` (N,)."""
        body = self._require_body()
        body.command(angles)
        client, substeps = self.client, self.spec.substeps
        read_motors, step_physics = body.motor_torques, pb.stepSimulation
        readings = []
        for _ in range(substeps):
            step_physics(client)
            readings.append(read_motors())
        self.physics_steps += substeps
        # the motors' torque averaged over the step (summed in order, the rows of an axis-0
        # reduction), plus the skin's share at the step's end
        motors = np.add.reduce(np.array(readings), axis=0) / substeps
        self.true_torques = body.transmitted_torques(motors)
        return self.sensor.read(self.true_torques, self.spec.control_dt)

    def _require_body(self) -> SnakeBody:
        if self.body is None:
            raise RuntimeError("SnakeWorld.reset(arena, angles) must be called before stepping")
        return self.body

    # --------------------------------------------------------------- queries

    def position(self) -> np.ndarray:
        """(3,) centre of mass in the logs' frame (x, height, y)."""
        return to_log_frame(self._require_body().centre_of_mass())

    def ground_position(self) -> np.ndarray:
        """(2,) centre of mass in the ground plane (PyBullet x, y)."""
        return self._require_body().centre_of_mass()[:2]

    # ---------------------------------------------------------------- render

    def render_top_view(
        self, width: int = 480, height: int = 360, span: float = 2.4, centre: tuple | None = None
    ) -> np.ndarray:
        """(height, width, 3) uint8 image from high above (nearly orthographic), ``span`` m wide,
        centred on ``centre`` (ground x, y; default: the snake)."""
        centre = self.ground_position() if centre is None else np.asarray(centre, dtype=float)
        c = self.client
        altitude = 20.0
        view = pb.computeViewMatrix(
            cameraEyePosition=[float(centre[0]), float(centre[1]), altitude],
            cameraTargetPosition=[float(centre[0]), float(centre[1]), 0.0],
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
            lightDirection=[0.3, 0.2, 1.0],
            shadow=0,
            physicsClientId=c,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

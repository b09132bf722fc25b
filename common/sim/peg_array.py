"""Randomized, seeded peg arrays and the trial start pose that goes with them.

The robot's experiments ran it through an array of vertical pegs; it moved mainly by pushing on
them (its low-friction sleeve gave the ground little grip). An :class:`Arena` is one such array
plus the snake's start pose, both drawn from one seed, so that two controllers can be compared
from identical starts.

Array model (every number a field of :class:`PegArraySpec`): a square lattice of spacing
``1 / sqrt(peg_density)`` (``peg_density`` in pegs per square metre), rotated by a random angle,
shifted by a random offset, each peg jittered uniformly by up to ``jitter * spacing`` in x and
y, pegs of radius ``peg_radius``, covering ``extent_behind`` m behind to ``extent_ahead`` m
ahead of the start and ``half_width`` m to either side. Pegs that would touch the body in its
start pose (with ``clearance``) are left out; the start pose is chosen among
``start_candidates`` seeded poses as the one that displaces the fewest pegs, so the body starts
among pegs rather than in a clearing of its own shape. ``peg_density = 0`` is open ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.sim.snake_body import SnakeBodySpec, planar_joint_positions


class PegArraySpec(BaseModel):
    """How peg arrays are drawn (lengths in metres)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    peg_density: float = Field(default=16.0, ge=0, le=60, description="pegs per m^2 (0 = none)")
    peg_radius: float = Field(default=0.03, gt=0, le=0.3)
    peg_height: float = Field(default=0.15, gt=0)
    jitter: float = Field(default=0.15, ge=0, le=0.5, description="share of the spacing")
    extent_ahead: float = Field(default=3.0, gt=0)
    extent_behind: float = Field(default=1.5, ge=0)
    half_width: float = Field(default=1.5, gt=0)
    clearance: float = Field(default=0.01, ge=0, description="gap kept around the start pose")
    heading_spread: float = Field(
        default=math.pi, ge=0, le=math.pi, description="start heading drawn in +-this, rad"
    )
    start_candidates: int = Field(
        default=48, ge=1, le=1000, description="start poses tried; the one touching fewest pegs"
    )
    start_turn: float = Field(
        default=0.4, ge=0, le=math.pi, description="candidates turn the heading by up to this"
    )

    @property
    def spacing(self) -> float:
        return math.inf if self.peg_density == 0 else 1.0 / math.sqrt(self.peg_density)


@dataclass(frozen=True)
class Arena:
    """One trial's world: peg centres and the snake's start pose (all in metres / radians)."""

    seed: int
    pegs: np.ndarray  # (n, 2) peg centres in the ground plane
    peg_radius: float
    peg_height: float
    head_xy: tuple[float, float]  # centre of the head module at the start
    heading: float  # direction the head points at the start


def _segment_distances(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(n_points, n_segments) distances from points to line segments in the plane."""
    d = ends - starts
    rel = points[:, None, :] - starts[None, :, :]
    t = np.clip((rel * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0.0, 1.0)
    nearest = starts[None] + t[..., None] * d[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=-1)


def body_outline(
    body: SnakeBodySpec, head_xy: tuple[float, float], heading: float, angles: np.ndarray
) -> np.ndarray:
    """(N + 1, 2) world points of the body's centre line (front of the head, then the joints)
    for a pose placed like :meth:`SnakeBody.reset_pose`."""
    local = planar_joint_positions(body, angles) + np.array([body.module_length / 2, 0.0])
    c, s = math.cos(heading), math.sin(heading)
    rotation = np.array([[c, -s], [s, c]])
    return local @ rotation.T + np.asarray(head_xy)


def sample_arena(
    seed: int,
    spec: PegArraySpec | None = None,
    body: SnakeBodySpec | None = None,
    start_angles: np.ndarray | None = None,
) -> Arena:
    """Draw the peg array and start pose of trial ``seed`` (same seed, same arena).

    ``start_angles`` is the body's shape at the start (the controller's initial angles), so
    that no peg touches it; straight when not given.
    """
    spec = spec if spec is not None else PegArraySpec()
    body = body if body is not None else SnakeBodySpec()
    angles = np.zeros(body.n_modules) if start_angles is None else np.asarray(start_angles)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EA5]))
    heading = float(rng.uniform(-spec.heading_spread, spec.heading_spread))
    if spec.peg_density == 0:
        return Arena(
            int(seed), np.zeros((0, 2)), spec.peg_radius, spec.peg_height, (0.0, 0.0), heading
        )
    pegs = _lattice(rng, spec, heading)
    # Place the body where it displaces the fewest pegs: removing pegs would leave a clearing
    # of the body's shape around it, from which it could not push off.
    reach = spec.peg_radius + body.radius + spec.clearance
    best: tuple[int, tuple[float, float], float, np.ndarray] | None = None
    for _ in range(spec.start_candidates):
        turn = float(rng.uniform(-spec.start_turn, spec.start_turn))
        head_xy = (
            float(rng.uniform(-0.5, 0.5) * spec.spacing),
            float(rng.uniform(-0.5, 0.5) * spec.spacing),
        )
        outline = body_outline(body, head_xy, heading + turn, angles)
        gaps = _segment_distances(pegs, outline[:-1], outline[1:]).min(axis=1)
        touching = gaps <= reach
        if best is None or int(touching.sum()) < best[0]:
            best = (int(touching.sum()), head_xy, heading + turn, touching)
    assert best is not None
    _, head_xy, heading, touching = best
    pegs = pegs[~touching]
    return Arena(
        seed=int(seed),
        pegs=pegs,
        peg_radius=spec.peg_radius,
        peg_height=spec.peg_height,
        head_xy=head_xy,
        heading=heading,
    )


def _lattice(rng: np.random.Generator, spec: PegArraySpec, heading: float) -> np.ndarray:
    """Jittered, randomly rotated and shifted square lattice covering the arena rectangle
    (the rectangle is aligned with the start heading)."""
    spacing = spec.spacing
    angle = rng.uniform(0, math.pi / 2)
    offset = rng.uniform(0, spacing, size=2)
    reach = math.hypot(max(spec.extent_ahead, spec.extent_behind), spec.half_width) + spacing
    count = math.ceil(reach / spacing)
    grid = np.arange(-count, count + 1) * spacing
    gx, gy = np.meshgrid(grid, grid, indexing="ij")
    points = np.stack([gx.ravel(), gy.ravel()], axis=1) + offset
    points += rng.uniform(-spec.jitter, spec.jitter, size=points.shape) * spacing
    c, s = math.cos(angle), math.sin(angle)
    points = points @ np.array([[c, -s], [s, c]]).T
    # Keep the rectangle around the start, in the start heading's frame.
    ch, sh = math.cos(heading), math.sin(heading)
    along = points[:, 0] * ch + points[:, 1] * sh
    across = -points[:, 0] * sh + points[:, 1] * ch
    inside = (
        (along <= spec.extent_ahead)
        & (along >= -spec.extent_behind - 1.0)
        & (np.abs(across) <= spec.half_width)
    )
    return points[inside]

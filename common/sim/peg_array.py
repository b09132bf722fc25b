"""Randomized, seeded peg arrays and the trial start pose that goes with them.

The robot's experiments ran it through an array of vertical pegs; it moved mainly by pushing on
them (its low-friction sleeve gave the ground little grip). An :class:`Arena` is one such array
plus the snake's start pose, both drawn from one seed, so that two controllers can be compared
from identical starts.

Array model (every number a field of :class:`PegArraySpec`): ``peg_density`` pegs per square
metre of radius ``peg_radius``, covering ``extent_behind`` m behind to ``extent_ahead`` m ahead
of the start and ``half_width`` m to either side, laid out by ``layout``:

- ``"lattice"`` (default): a square lattice of spacing ``1 / sqrt(peg_density)``, rotated by a
  random angle, shifted by a random offset, each peg jittered uniformly by up to
  ``jitter * spacing`` in x and y.
- ``"poisson"``: maximal Poisson-disk (blue-noise) sampling: no two pegs closer than
  ``poisson_distance`` and no ground point much farther than that from a peg, the distance
  chosen from ``peg_density`` (``sqrt(POISSON_PACKING / peg_density)``, 0.81 spacing; the
  density comes out within a few per cent). No rows, a wider spread of scores; but over 24
  seeded arrays it wedged the body more often than the lattice (torque tails near the 7 N m
  limit, amplitudes wound up past 4 rad) and still trapped one trial, so it is not the default.

Start pose, lattice: the first of ``start_candidates`` seeded poses that touches no peg (with
``clearance``); if none does, the one touching the fewest, and those pegs are left out. Taking a
peg out leaves a hole of about a spacing beside the body, in which the torque-free body (window
amplitudes near 1.7 rad, a tight coil) curls up with nothing to push on and undulates in place:
that trapped 2 of 24 seeded trials with the former 48 candidates, none of 48 with 1000.
Start pose, poisson: the body is placed first and pegs are sampled around it, up to
``clearance`` from it, so it starts among pegs and leaves no hole. ``peg_density = 0`` is open
ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from seasnake.common.sim.snake_body import SnakeBodySpec, planar_joint_positions

#: ``poisson`` layout: pegs per square ``poisson_distance`` of a maximal Poisson-disk sample
#: (random sequential placement to saturation covers 55 % of the plane with discs of that
#: diameter, 0.70; the finite rectangle, the body kept clear and the fill order give 0.67,
#: measured: peg_density 16 gives 15.5-16.6 pegs per square metre over 24 seeds).
POISSON_PACKING = 0.67
#: ``poisson`` layout: candidates placed per vectorized batch, and batches of uniform
#: candidates before the grid fill.
POISSON_BATCH = 256
POISSON_ROUNDS = 8
#: ``poisson`` layout: the fill grid's step, as a share of ``poisson_distance``.
POISSON_FILL_STEP = 0.25


class PegArraySpec(BaseModel):
    """How peg arrays are drawn (lengths in metres)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    layout: Literal["lattice", "poisson"] = Field(
        default="lattice", description="how pegs are placed (see the module docstring)"
    )
    peg_density: float = Field(default=16.0, ge=0, le=60, description="pegs per m^2 (0 = none)")
    peg_radius: float = Field(default=0.03, gt=0, le=0.3)
    peg_height: float = Field(default=0.15, gt=0)
    jitter: float = Field(
        default=0.15, ge=0, le=0.5, description="lattice: jitter as a share of the spacing"
    )
    extent_ahead: float = Field(default=3.0, gt=0)
    extent_behind: float = Field(default=1.5, ge=0)
    half_width: float = Field(default=1.5, gt=0)
    clearance: float = Field(default=0.01, ge=0, description="gap kept around the start pose")
    heading_spread: float = Field(
        default=math.pi, ge=0, le=math.pi, description="start heading drawn in +-this, rad"
    )
    start_candidates: int = Field(
        default=1000,
        ge=1,
        le=10000,
        description="lattice: start poses tried, the first touching no peg (else the fewest)",
    )
    start_turn: float = Field(
        default=0.4, ge=0, le=math.pi, description="candidates turn the heading by up to this"
    )

    @property
    def spacing(self) -> float:
        return math.inf if self.peg_density == 0 else 1.0 / math.sqrt(self.peg_density)

    @property
    def poisson_distance(self) -> float:
        """``poisson`` layout: least distance between peg centres (metres)."""
        return math.inf if self.peg_density == 0 else math.sqrt(POISSON_PACKING / self.peg_density)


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
    reach = spec.peg_radius + body.radius + spec.clearance
    if spec.layout == "poisson":
        head_xy = (0.0, 0.0)
        outline = body_outline(body, head_xy, heading, angles)
        pegs = _poisson(rng, spec, heading, outline, reach)
    else:
        head_xy, heading, pegs = _place_on_lattice(
            rng, spec, body, angles, _lattice(rng, spec, heading), heading, reach
        )
    return Arena(
        seed=int(seed),
        pegs=pegs,
        peg_radius=spec.peg_radius,
        peg_height=spec.peg_height,
        head_xy=head_xy,
        heading=heading,
    )


def _covered_rectangle(spec: PegArraySpec) -> tuple[float, float, float]:
    """(behind, ahead, half width) of the covered rectangle in the start heading's frame; the
    extra metre behind is the body's length behind the head."""
    return -spec.extent_behind - 1.0, spec.extent_ahead, spec.half_width


def _to_world(along: np.ndarray, across: np.ndarray, heading: float) -> np.ndarray:
    ch, sh = math.cos(heading), math.sin(heading)
    return np.stack([along * ch - across * sh, along * sh + across * ch], axis=1)


def _squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) squared distances, as one matrix product (the batches are large)."""
    return (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)


def _keep_apart(candidates: np.ndarray, kept: np.ndarray, least: float) -> np.ndarray:
    """``kept`` plus, in order, each candidate at least ``least`` from every peg kept so far."""
    squared = least * least
    if len(kept):
        candidates = candidates[_squared_distances(candidates, kept).min(axis=1) >= squared]
    if len(candidates) == 0:
        return kept
    too_close = _squared_distances(candidates, candidates) < squared
    taken = np.zeros(len(candidates), dtype=bool)
    blocked = np.zeros(len(candidates), dtype=bool)
    for i in range(len(candidates)):
        if not blocked[i]:
            taken[i] = True
            blocked |= too_close[i]
    return np.concatenate([kept, candidates[taken]])


def _poisson(
    rng: np.random.Generator,
    spec: PegArraySpec,
    heading: float,
    outline: np.ndarray,
    reach: float,
) -> np.ndarray:
    """Maximal Poisson-disk pegs in the covered rectangle, none within ``reach`` of the body's
    centre line ``outline``: random sequential placement (uniform candidates, each kept when
    ``poisson_distance`` from all kept), then a shuffled, jittered grid of step
    ``POISSON_FILL_STEP * poisson_distance`` fills every gap that could still take a peg."""
    behind, ahead, half_width = _covered_rectangle(spec)
    low, high = np.array([behind, -half_width]), np.array([ahead, half_width])
    least = spec.poisson_distance

    step = POISSON_FILL_STEP * least
    xs = np.arange(behind + step / 2, ahead, step)
    ys = np.arange(-half_width + step / 2, half_width, step)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    grid = grid[rng.permutation(len(grid))]
    grid += rng.uniform(-step / 2, step / 2, size=grid.shape)
    uniform = rng.uniform(low, high, size=(POISSON_ROUNDS * POISSON_BATCH, 2))
    candidates = np.concatenate([uniform, grid])
    world = _to_world(candidates[:, 0], candidates[:, 1], heading)
    candidates = candidates[
        _segment_distances(world, outline[:-1], outline[1:]).min(axis=1) > reach
    ]
    kept = np.zeros((0, 2))
    for start in range(0, len(candidates), POISSON_BATCH):
        kept = _keep_apart(candidates[start : start + POISSON_BATCH], kept, least)
    return _to_world(kept[:, 0], kept[:, 1], heading)


def _place_on_lattice(
    rng: np.random.Generator,
    spec: PegArraySpec,
    body: SnakeBodySpec,
    angles: np.ndarray,
    pegs: np.ndarray,
    heading: float,
    reach: float,
) -> tuple[tuple[float, float], float, np.ndarray]:
    """Start pose among ``start_candidates`` that displaces the fewest lattice pegs (removing
    pegs leaves a clearing of the body's shape, from which it could not push off); returns it
    and the pegs that do not touch it."""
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
        if best[0] == 0:
            break  # nothing to take out: no later candidate can do better
    assert best is not None
    _, head_xy, heading, touching = best
    return head_xy, heading, pegs[~touching]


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

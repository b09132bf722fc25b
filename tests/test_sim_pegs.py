"""Peg arrays: seeded, configurable, and a start pose that touches no peg."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from seasnake.common.sim.peg_array import (
    PegArraySpec,
    _covered_rectangle,
    _lattice,
    _segment_distances,
    _to_world,
    body_outline,
    sample_arena,
)
from seasnake.common.sim.robot import start_angles
from seasnake.common.sim.snake_body import SnakeBodySpec

BODY = SnakeBodySpec()
POSE = start_angles()
LAYOUTS = ("lattice", "poisson")


def nearest_peg_distances(pegs: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(points[:, None] - pegs[None], axis=-1).min(axis=1)


def start_gaps(arena) -> np.ndarray:
    """Each peg's distance to the body's centre line in the start pose."""
    outline = body_outline(BODY, arena.head_xy, arena.heading, POSE)
    return _segment_distances(arena.pegs, outline[:-1], outline[1:]).min(axis=1)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_same_seed_same_arena_other_seed_other_arena(layout: str) -> None:
    spec = PegArraySpec(layout=layout)
    a = sample_arena(7, spec, start_angles=POSE)
    b = sample_arena(7, spec, start_angles=POSE)
    c = sample_arena(8, spec, start_angles=POSE)
    assert np.array_equal(a.pegs, b.pegs)
    assert (a.head_xy, a.heading) == (b.head_xy, b.heading)
    assert a.pegs.shape != c.pegs.shape or not np.allclose(a.pegs, c.pegs)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_start_pose_touches_no_peg(layout: str) -> None:
    spec = PegArraySpec(layout=layout)
    for seed in range(5):
        arena = sample_arena(seed, spec, start_angles=POSE)
        assert start_gaps(arena).min() > arena.peg_radius + BODY.radius + spec.clearance - 1e-9


def test_density_spacing_and_radius_follow_the_spec() -> None:
    spec = PegArraySpec(layout="lattice", peg_density=16.0, peg_radius=0.03, jitter=0.0)
    assert spec.spacing == pytest.approx(0.25)
    arena = sample_arena(3, spec, start_angles=POSE)
    assert arena.peg_radius == 0.03
    # Without jitter the lattice's nearest neighbours are exactly one spacing apart.
    d = np.linalg.norm(arena.pegs[:, None] - arena.pegs[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert np.median(d.min(axis=1)) == pytest.approx(0.25, abs=1e-9)
    # Pegs per square metre over the covered rectangle, about the requested density.
    area = (spec.extent_ahead + spec.extent_behind + 1.0) * 2 * spec.half_width
    assert len(arena.pegs) / area == pytest.approx(16.0, rel=0.15)


@pytest.mark.parametrize("density", [12.0, 16.0, 24.0])
def test_poisson_pegs_keep_their_distance_at_the_requested_density(density: float) -> None:
    spec = PegArraySpec(layout="poisson", peg_density=density)
    behind, ahead, half_width = _covered_rectangle(spec)
    area = (ahead - behind) * 2 * half_width
    for seed in range(3):
        pegs = sample_arena(seed, spec, start_angles=POSE).pegs
        d = np.linalg.norm(pegs[:, None] - pegs[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert d.min() >= spec.poisson_distance - 1e-9
        assert spec.poisson_distance == pytest.approx(0.81 * spec.spacing, rel=0.02)
        assert len(pegs) / area == pytest.approx(density, rel=0.06)


def test_poisson_array_leaves_no_pocket_and_no_clearing_at_the_start() -> None:
    """Maximal sampling: every ground point away from the body is within about one peg
    distance of a peg (a lattice with a peg taken out for the start pose leaves a hole of a
    full spacing, where the body could curl up with nothing to push on), and pegs come up to
    the start pose."""
    spec = PegArraySpec(layout="poisson")
    behind, ahead, half_width = _covered_rectangle(spec)
    reach = spec.peg_radius + BODY.radius + spec.clearance
    along, across = np.meshgrid(
        np.linspace(behind + 0.3, ahead - 0.3, 120),
        np.linspace(-half_width + 0.3, half_width - 0.3, 70),
    )
    for seed in range(3):
        arena = sample_arena(seed, spec, start_angles=POSE)
        probes = _to_world(along.ravel(), across.ravel(), arena.heading) + arena.head_xy
        outline = body_outline(BODY, arena.head_xy, arena.heading, POSE)
        off_body = _segment_distances(probes, outline[:-1], outline[1:]).min(axis=1) > 0.3
        pockets = nearest_peg_distances(arena.pegs, probes[off_body])
        assert pockets.max() < 1.4 * spec.poisson_distance
        # The nearest pegs stand within a peg distance of the body's surface all along it.
        gaps = start_gaps(arena) - reach
        assert (gaps < spec.poisson_distance).sum() >= 6


def hole_next_to_start(arena) -> float:
    """Largest distance to the nearest peg over ground points within 0.3 m of the start pose's
    centre line: a peg taken out for the body leaves a hole of about a lattice spacing."""
    outline = body_outline(BODY, arena.head_xy, arena.heading, POSE)
    xs = np.arange(-0.9, 0.9, 0.02)
    probes = np.stack(np.meshgrid(xs, xs), axis=-1).reshape(-1, 2) + outline.mean(axis=0)
    near = _segment_distances(probes, outline[:-1], outline[1:]).min(axis=1) < 0.3
    return float(nearest_peg_distances(arena.pegs, probes[near]).max())


def test_lattice_start_pose_takes_no_peg_out() -> None:
    """The start pose is one that touches no lattice peg, so it leaves no hole: with the former
    48 candidates, seed 4 started where a peg was taken out, and the snake curled up in that
    hole with nothing to push on (32.6 cycles/m)."""
    spec = PegArraySpec(layout="lattice")
    for seed in range(6):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EA5]))
        heading = float(rng.uniform(-spec.heading_spread, spec.heading_spread))
        arena = sample_arena(seed, spec, start_angles=POSE)
        assert len(arena.pegs) == len(_lattice(rng, spec, heading))
        assert hole_next_to_start(arena) < 0.22
    former = sample_arena(4, PegArraySpec(layout="lattice", start_candidates=48), start_angles=POSE)
    assert hole_next_to_start(former) > 0.24


def test_former_lattice_arenas_are_still_drawn() -> None:
    """``start_candidates=48`` draws exactly the arenas of the former default, whose calibration
    numbers docs/sim.md quotes."""
    arena = sample_arena(4, PegArraySpec(layout="lattice", start_candidates=48), start_angles=POSE)
    assert len(arena.pegs) == 261
    assert arena.heading == pytest.approx(2.633367941110124, abs=1e-12)
    assert arena.head_xy == pytest.approx((0.06237684610922656, -0.07443525009571597), abs=1e-12)
    assert float(np.abs(arena.pegs).sum()) == pytest.approx(556.514925558939, abs=1e-9)


def test_open_ground_has_no_pegs() -> None:
    for layout in LAYOUTS:
        arena = sample_arena(1, PegArraySpec(layout=layout, peg_density=0), start_angles=POSE)
        assert arena.pegs.shape == (0, 2)
        assert math.isfinite(arena.heading)


def test_invalid_specs_are_rejected_clearly() -> None:
    with pytest.raises(ValidationError, match="peg_density"):
        PegArraySpec(peg_density=-1)
    with pytest.raises(ValidationError, match="jitter"):
        PegArraySpec(jitter=2.0)
    with pytest.raises(ValidationError, match="layout"):
        PegArraySpec(layout="hexagonal")
    with pytest.raises(ValidationError, match="extra"):
        PegArraySpec(min_distance=0.5)

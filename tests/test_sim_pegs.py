"""Peg arrays: seeded, configurable, and a start pose that touches no peg."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from common.sim.peg_array import PegArraySpec, _segment_distances, body_outline, sample_arena
from common.sim.robot import start_angles
from common.sim.snake_body import SnakeBodySpec

BODY = SnakeBodySpec()
POSE = start_angles()


def test_same_seed_same_arena_other_seed_other_arena() -> None:
    a = sample_arena(7, start_angles=POSE)
    b = sample_arena(7, start_angles=POSE)
    c = sample_arena(8, start_angles=POSE)
    assert np.array_equal(a.pegs, b.pegs)
    assert (a.head_xy, a.heading) == (b.head_xy, b.heading)
    assert a.pegs.shape != c.pegs.shape or not np.allclose(a.pegs, c.pegs)


def test_start_pose_touches_no_peg() -> None:
    for seed in range(5):
        arena = sample_arena(seed, start_angles=POSE)
        outline = body_outline(BODY, arena.head_xy, arena.heading, POSE)
        gaps = _segment_distances(arena.pegs, outline[:-1], outline[1:]).min(axis=1)
        assert gaps.min() > arena.peg_radius + BODY.radius


def test_density_spacing_and_radius_follow_the_spec() -> None:
    spec = PegArraySpec(peg_density=16.0, peg_radius=0.03, jitter=0.0)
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


def test_open_ground_has_no_pegs() -> None:
    arena = sample_arena(1, PegArraySpec(peg_density=0), start_angles=POSE)
    assert arena.pegs.shape == (0, 2)
    assert math.isfinite(arena.heading)


def test_invalid_specs_are_rejected_clearly() -> None:
    with pytest.raises(ValidationError, match="peg_density"):
        PegArraySpec(peg_density=-1)
    with pytest.raises(ValidationError, match="jitter"):
        PegArraySpec(jitter=2.0)

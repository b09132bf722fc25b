"""The shape-space controller's own rules (the hardware reproduction is in test_hardware_import)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from seasnake.common.shape_control import ACTION_INCREMENTS, NO_CHANGE, ShapeController
from seasnake.common.shape_params import ShapeParams


def test_params_defaults_follow_the_spec_table() -> None:
    p = ShapeParams()
    assert (p.n_modules, p.n_windows, p.steepness) == (16, 6, 200.0)
    assert (p.ws0, p.wT, p.A0, p.dt) == (3 * math.pi, 1.8, math.pi / 4, math.pi / 160)
    assert p.M == (1.5,) * 6 + (2.0,) * 6
    assert p.B == (3.0,) * 6 + (1.0,) * 6
    assert p.K == (4.0,) * 6 + (1.0,) * 6
    assert p.tauD == (3.0,) * 6 + (0.0,) * 6


def test_params_defaults_scale_with_windows_and_validate_lengths() -> None:
    p = ShapeParams(n_windows=4)
    assert p.M == (1.5,) * 4 + (2.0,) * 4
    with pytest.raises(ValidationError, match="2 \\* n_windows"):
        ShapeParams(M=(1.0,) * 5)
    with pytest.raises(ValidationError):
        p.with_diagonals(M=[0.0] * 8)
    q = p.with_diagonals(K=[2.0] * 8, tauD=[3.5] * 4 + [0.0] * 4)
    assert q.K == (2.0,) * 8 and q.tauD[0] == 3.5 and q.M == p.M
    with pytest.raises(ValidationError):
        q.n_windows = 3  # frozen


def test_initial_state_and_first_step_quirks() -> None:
    ctrl = ShapeController()
    np.testing.assert_allclose(ctrl.boundaries, np.arange(7) / 3 - 2 / 3)
    assert np.all(ctrl.x[:6] == math.pi / 2) and np.all(ctrl.x[6:] == 3 * math.pi)
    assert np.all(ctrl.commanded_shape[:6] == math.pi / 4)
    assert ctrl.step_count == 0 and ctrl.theta == 0.0 and ctrl.phi == 0.0
    angles = ctrl.angles
    assert angles[-1] == -math.pi / 2
    assert np.all(angles[1:-1:2] == 0.0)  # even modules (1-based) are dorsal, commanded 0
    # With zero torques the force is exactly tauD, and the window states show x before step 2.
    zero = np.zeros(16)
    np.testing.assert_array_equal(ctrl.shape_force(zero), np.array(ShapeParams().tauD))
    states = ctrl.window_states(zero)
    assert states.shape == (6, 7)
    np.testing.assert_allclose(states[:, 0], 1.8 / 320)  # tau_mod of step c = 1
    np.testing.assert_array_equal(states[:, 1], math.pi / 2)
    np.testing.assert_array_equal(states[:, 3], 3.0)
    np.testing.assert_array_equal(states[:, 5:], [[math.pi / 4, 3 * math.pi]] * 6)


def test_views_do_not_mutate_and_step_advances() -> None:
    rng = np.random.default_rng(0)
    ctrl = ShapeController()
    tau = rng.normal(size=16)
    before = (ctrl.x, ctrl.v, ctrl.boundaries, ctrl.angles)
    force = ctrl.shape_force(tau)
    ctrl.window_states(tau)
    for old, new in zip(before, (ctrl.x, ctrl.v, ctrl.boundaries, ctrl.angles), strict=True):
        np.testing.assert_array_equal(old, new)
    ctrl.step(tau)
    np.testing.assert_array_equal(ctrl.force, force)
    assert ctrl.step_count == 1
    assert ctrl.theta == pytest.approx(1.8 * math.pi / 160)
    # after the step, Ac = A (no shift on the first step: l_0 = -2/3)
    np.testing.assert_array_equal(ctrl.commanded_shape, ctrl.x)
    ctrl.reset()
    assert ctrl.step_count == 0 and np.all(ctrl.v == 0)


def test_window_shift_moves_blocks_toward_the_tail() -> None:
    ctrl = ShapeController()
    tau = np.zeros(16)
    shifted_at = None
    for k in range(400):
        x_before = ctrl.x
        ctrl.step(tau)
        if ctrl.phi != 0.0:
            shifted_at = k
            break
    assert shifted_at is not None
    assert ctrl.phi == ctrl.theta
    # x after the admittance update, then (b0, b0, b1, ..., b4) per block
    x = ctrl.x
    assert x[0] == x[1] and x[6] == x[7]
    assert not np.array_equal(x, x_before)


def test_policy_mode_applies_increments_within_limits() -> None:
    ctrl = ShapeController(mode="policy")
    tau = np.zeros(16)
    x0 = ctrl.x
    actions = np.array([8, 0, NO_CHANGE, 2, 6, 4])
    ctrl.step(tau, actions)
    expected = x0.copy()
    expected[:6] += ACTION_INCREMENTS[actions, 0]
    expected[6:] += ACTION_INCREMENTS[actions, 1]
    np.testing.assert_allclose(ctrl.x, expected)
    np.testing.assert_array_equal(ctrl.v, 0.0)
    with pytest.raises(ValueError, match="policy mode needs"):
        ctrl.step(tau)
    with pytest.raises(ValueError, match=r"0\.\.8"):
        ctrl.step(tau, np.array([9, 4, 4, 4, 4, 4]))
    with pytest.raises(ValueError, match="only accepted in policy mode"):
        ShapeController().step(tau, actions)


def test_policy_mode_refuses_increments_below_the_robot_limits() -> None:
    params = ShapeParams(A0=0.001, ws0=0.34)
    ctrl = ShapeController(params, mode="policy")
    # x starts at A = 0.002, O = 0.34: decreasing A twice would cross 0, O once crosses 1/3.
    for _ in range(3):
        ctrl.step(np.zeros(16), np.zeros(6, dtype=np.int64))  # action 0: (-dA, -dO)
    assert np.all(ctrl.x[:6] >= 0.0)
    assert np.all(ctrl.x[6:] >= 1 / 3)
    np.testing.assert_allclose(ctrl.x[6:], 0.34)


def test_other_body_sizes_run() -> None:
    params = ShapeParams(n_modules=12, n_windows=4)
    ctrl = ShapeController(params)
    angles = ctrl.step(np.ones(12))
    assert angles.shape == (12,) and angles[-1] == -math.pi / 2
    assert ctrl.window_states(np.ones(12)).shape == (4, 7)
    with pytest.raises(ValueError, match="12 joint torques"):
        ctrl.step(np.ones(16))
    x = ctrl.x
    with pytest.raises(ValueError, match="finite"):
        ctrl.step(np.full(12, np.nan))
    np.testing.assert_array_equal(ctrl.x, x)  # refused before any change

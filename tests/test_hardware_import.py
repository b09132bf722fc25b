"""Rebuild-and-verify import of the robot logs (shared hardware logs and unseen synthetic ones)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_legacy_log import write_synthetic_snake

from seasnake.common.hardware_import import (
    REPRODUCTION_TOLERANCE,
    find_snake_files,
    import_snake_file,
    increments_to_actions,
)
from seasnake.common.legacy_log import LegacyLogError, read_legacy_log
from seasnake.common.shape_control import ShapeController
from seasnake.common.shape_params import ShapeParams
from seasnake.common.trial_db import read_trials, trials_to_bytes


@pytest.fixture(scope="module")
def hardware_imports(hardware_trials: Path):
    files = find_snake_files([hardware_trials])
    return {path.stem: import_snake_file(path) for path in files}


def test_finds_all_shipped_logs(hardware_trials: Path) -> None:
    files = find_snake_files([hardware_trials, hardware_trials / "compliant"])
    assert len(files) == 3  # folders are searched recursively, duplicates dropped


def test_every_compliant_log_reproduces(hardware_imports) -> None:
    compliant = [t for t in hardware_imports.values() if t.controller == "compliant"]
    assert len(compliant) == 1  # the other 7 reproduce in test_shipped_trials (with ../shared)
    for trial in compliant:
        assert trial.verified, trial.name
        assert trial.reproduction_error <= REPRODUCTION_TOLERANCE, trial.name
        assert trial.source == "hardware" and trial.original_file == f"{trial.name}.snake"
        assert trial.params == ShapeParams()  # the logs' constants are the spec's


def test_compliant_import_keeps_the_logged_data(hardware_trials: Path, hardware_imports) -> None:
    path = hardware_trials / "compliant" / "reverse-50639.snake"
    log = read_legacy_log(path)
    trial = hardware_imports["reverse-50639"]
    np.testing.assert_array_equal(trial.tau_ext, log.tau_ext)
    np.testing.assert_array_equal(trial.position, log.position)
    np.testing.assert_allclose(trial.shape_force, log.tau_applied, atol=1e-12, rtol=0)
    np.testing.assert_allclose(trial.angles, log.commanded_angles, atol=1e-12, rtol=0)
    # the rebuilt state: x before step 0 is the spec's initial shape, the phase advances by wT dt
    np.testing.assert_array_equal(trial.initial_shape[:6], np.pi / 2)
    np.testing.assert_allclose(trial.phase, np.arange(1, trial.steps + 1) * 1.8 * np.pi / 160)
    # each step's window states show x as it was after the previous step
    np.testing.assert_array_equal(trial.window_states[1:, :, 1], trial.desired_shape[:-1, :6])
    np.testing.assert_array_equal(trial.window_states[1:, :, 2], trial.desired_shape[:-1, 6:])
    np.testing.assert_array_equal(trial.window_states[:, :, 3], trial.shape_force[:, :6])


def test_learned_logs_keep_their_states_and_actions(hardware_trials: Path, hardware_imports):
    path = hardware_trials / "learned" / "forward-50445.snake"
    log = read_legacy_log(path)
    trial = hardware_imports["forward-50445"]
    assert trial.controller == "learned" and trial.reproduction_error is None
    assert not trial.verified and trial.params.tauD[0] == 3.5
    np.testing.assert_array_equal(trial.window_states, log.window_states)
    assert trial.logged_actions.shape == (521, 6)
    # dsigmaD -> index 3*iA + iO: check one step by hand
    k, j = 0, 2
    d_a, d_o = log.dsigma[k, j], log.dsigma[k, 6 + j]
    expected = 3 * (int(np.sign(d_a)) + 1) + (int(np.sign(d_o)) + 1)
    assert trial.logged_actions[k, j] == expected
    assert np.isnan(trial.position).all(axis=1).sum() == 28


def test_increments_map_to_the_nine_actions() -> None:
    increments = np.array([[-0.005] * 6 + [-0.012] * 6, [0.0] * 6 + [0.012] * 6])
    np.testing.assert_array_equal(increments_to_actions(increments), [[0] * 6, [5] * 6])
    with pytest.raises(LegacyLogError, match="increments other than"):
        increments_to_actions(np.full((1, 12), 0.003))


def test_unseen_synthetic_compliant_log_is_rebuilt_exactly(tmp_path: Path) -> None:
    params = ShapeParams().with_diagonals(
        M=[1.2] * 6 + [2.5] * 6, B=[2.0] * 6 + [1.5] * 6, K=[5.0] * 6 + [0.5] * 6
    )
    path = write_synthetic_snake(tmp_path / "forward-90001.snake", seed=11, params=params)
    trial = import_snake_file(path)
    assert trial.verified and trial.reproduction_error <= 1e-12
    assert trial.params == params  # the gains were read from the log, not assumed
    assert np.isnan(trial.position[40:60]).all() and np.isfinite(trial.position[:40]).all()
    # an independent controller run gives the same desired shapes
    ctrl = ShapeController(params)
    for k in range(25):
        ctrl.step(trial.tau_ext[k])
    np.testing.assert_array_equal(ctrl.x, trial.desired_shape[24])
    back = next(read_trials(trials_to_bytes([trial])))
    assert back.content_digest() == trial.content_digest()


def test_log_that_does_not_reproduce_is_refused_unless_allowed(tmp_path: Path) -> None:
    path = write_synthetic_snake(tmp_path / "reverse-90002.snake", n_steps=60, tamper=1e-6)
    with pytest.raises(LegacyLogError, match=r"reverse-90002\.snake: compliant log does not"):
        import_snake_file(path)
    trial = import_snake_file(path, allow_unverified=True)
    assert not trial.verified
    assert trial.reproduction_error == pytest.approx(1e-6, rel=1e-3)


def test_unseen_synthetic_learned_log(tmp_path: Path) -> None:
    path = write_synthetic_snake(tmp_path / "x.snake", n_steps=50, controller="learned", seed=5)
    trial = import_snake_file(path)
    assert trial.controller == "learned" and trial.logged_actions.shape == (50, 6)
    # the logged states' shapes are the policy-mode controller's x before each step
    np.testing.assert_array_equal(trial.desired_shape[:-1, :6], trial.window_states[1:, :, 1])
    assert "direction" not in trial.extra

"""The torque-sensor model: seeded, identity when ideal, statistics as specified, robust to bad
input, and its defaults recovered by the fit on the robot's compliant logs."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from pydantic import ValidationError

from seasnake.common.sim.torque_sensor import (
    ROBOT_JOINT_BIAS,
    SensorKindSpec,
    TorqueSensor,
    TorqueSensorSpec,
)

DT = math.pi / 160
N = 16
LATERAL = (np.arange(1, N + 1) % 2) == 1
REPO = Path(__file__).resolve().parents[1]


def _sensor(spec: TorqueSensorSpec | None = None, seed: int = 7) -> TorqueSensor:
    sensor = TorqueSensor(spec, N, LATERAL)
    sensor.reset(seed)
    return sensor


def _run(sensor: TorqueSensor, true_tau: np.ndarray) -> np.ndarray:
    return np.array([sensor.read(row, DT) for row in true_tau])


def _true_torques(steps: int, seed: int = 0) -> np.ndarray:
    t = np.arange(steps)[:, None] * DT
    wave = 1.5 * np.sin(1.8 * t + np.arange(N) * 0.6)
    return wave + 0.3 * np.random.default_rng(seed).standard_normal((steps, N))


def test_same_seed_same_readings_and_different_seeds_differ():
    true_tau = _true_torques(1200)  # more than two noise blocks
    a = _run(_sensor(seed=11), true_tau)
    b = _run(_sensor(seed=11), true_tau)
    np.testing.assert_array_equal(a, b)
    again = _sensor(seed=3)
    _run(again, true_tau[:100])
    again.reset(11)  # a reset forgets the previous trial entirely
    np.testing.assert_array_equal(_run(again, true_tau), a)
    c = _run(_sensor(seed=12), true_tau)
    assert np.abs(a - c).mean() > 0.05
    assert np.isfinite(a).all()


def test_ideal_and_disabled_sensors_are_the_identity():
    true_tau = _true_torques(300) * 50  # beyond the full scale, too
    for spec in (TorqueSensorSpec.ideal(), TorqueSensorSpec(enabled=False)):
        assert spec.is_ideal
        sensor = TorqueSensor(spec, N, LATERAL)  # no reset needed
        np.testing.assert_array_equal(_run(sensor, true_tau), true_tau)
    assert not TorqueSensorSpec().is_ideal


def test_default_spec_is_the_fit_and_offsets_include_the_robots_bias():
    spec = TorqueSensorSpec()
    assert spec.joint_bias == ROBOT_JOINT_BIAS and len(spec.joint_bias) == N
    zero_draws = spec.model_copy(
        update={
            "lateral": SensorKindSpec(drift_std=0.13, drift_time=0.82),
            "dorsal": SensorKindSpec(drift_std=0.13, drift_time=0.82),
        }
    )
    np.testing.assert_array_equal(_sensor(zero_draws).offset, np.array(ROBOT_JOINT_BIAS))


def test_offset_std_per_kind_over_trials():
    spec = TorqueSensorSpec(
        lateral=SensorKindSpec(offset_std=0.5),
        dorsal=SensorKindSpec(offset_std=0.1),
        joint_bias=(),
        lowpass_time=0.0,
        stale_probability=0.0,
    )
    sensor = TorqueSensor(spec, N, LATERAL)
    offsets = []
    for seed in range(500):
        sensor.reset(seed)
        offsets.append(sensor.offset)
        # with no drift and no noise a reading is the truth plus the trial's offset
        np.testing.assert_allclose(sensor.read(np.full(N, 0.25), DT), 0.25 + sensor.offset)
    offsets = np.array(offsets)
    assert offsets[:, LATERAL].std() == pytest.approx(0.5, rel=0.06)
    assert offsets[:, ~LATERAL].std() == pytest.approx(0.1, rel=0.06)
    assert abs(offsets.mean()) < 0.02


def test_long_run_statistics_match_the_spec():
    drift_std, drift_time, noise_std = 0.3, 0.2, 0.05
    spec = TorqueSensorSpec(
        lateral=SensorKindSpec(drift_std=drift_std, drift_time=drift_time, noise_std=noise_std),
        dorsal=SensorKindSpec(drift_std=drift_std / 3, drift_time=drift_time, noise_std=0.0),
        joint_bias=(),
        lowpass_time=0.0,
        stale_probability=0.0,
    )
    steps = 40_000  # ~3900 drift time constants
    readings = _run(_sensor(spec), np.zeros((steps, N)))
    rho = math.exp(-DT / drift_time)
    lateral, dorsal = readings[:, LATERAL], readings[:, ~LATERAL]
    assert lateral.std() == pytest.approx(math.hypot(drift_std, noise_std), rel=0.05)
    assert dorsal.std() == pytest.approx(drift_std / 3, rel=0.05)
    step_lateral = math.sqrt(2 * (1 - rho) * drift_std**2 + 2 * noise_std**2)
    step_dorsal = math.sqrt(2 * (1 - rho)) * drift_std / 3
    assert np.diff(lateral, axis=0).std() == pytest.approx(step_lateral, rel=0.03)
    assert np.diff(dorsal, axis=0).std() == pytest.approx(step_dorsal, rel=0.03)
    lag1 = np.mean(dorsal[1:] * dorsal[:-1]) / np.mean(dorsal * dorsal)
    assert lag1 == pytest.approx(rho, abs=0.01)


def test_lowpass_and_stale_frames():
    drift_std, drift_time, lowpass = 0.2, 0.3, 0.07
    spec = TorqueSensorSpec(
        lateral=SensorKindSpec(drift_std=drift_std, drift_time=drift_time),
        dorsal=SensorKindSpec(drift_std=drift_std, drift_time=drift_time),
        joint_bias=(),
        lowpass_time=lowpass,
        stale_probability=0.1,
    )
    steps = 30_000
    readings = _run(_sensor(spec), np.zeros((steps, N)))
    stale = (np.diff(readings, axis=0) == 0).all(axis=1)
    assert stale.mean() == pytest.approx(0.1, abs=0.01)
    # an AR(1) drift (rho) through y_k = beta y_{k-1} + (1 - beta) d_k keeps this variance
    rho, beta = math.exp(-DT / drift_time), math.exp(-DT / lowpass)
    kept = (1 - beta) ** 2 * (1 + beta * rho) / ((1 - beta**2) * (1 - beta * rho))
    assert readings.std() == pytest.approx(drift_std * math.sqrt(kept), rel=0.05)
    # a step in the true torque reaches the reading through the filter
    step_sensor = _sensor(
        TorqueSensorSpec(
            lateral=SensorKindSpec(),
            dorsal=SensorKindSpec(),
            joint_bias=(),
            lowpass_time=lowpass,
            stale_probability=0.0,
        )
    )
    step_sensor.read(np.zeros(N), DT)
    first = step_sensor.read(np.ones(N), DT)
    np.testing.assert_allclose(first, 1 - beta)


@settings(max_examples=60, deadline=None)
@given(
    arrays(
        np.float64,
        (5, N),
        elements=st.floats(allow_nan=False, allow_infinity=False, width=64),
    ),
    st.integers(min_value=0, max_value=2**63 - 1),
)
def test_finite_input_never_reads_nan(true_tau, seed):
    sensor = _sensor(seed=seed)
    for row in true_tau:
        reading = sensor.read(row, DT)
        assert np.isfinite(reading).all()
        assert np.abs(reading).max() < 25.0
    assert sensor.nan_inputs == 0


def test_nan_input_reads_nan_there_counts_and_does_not_poison_the_state():
    sensor = _sensor(TorqueSensorSpec(stale_probability=0.0))
    sensor.read(np.ones(N), DT)
    bad = np.ones(N)
    bad[3] = math.nan
    bad[5] = math.inf
    reading = sensor.read(bad, DT)
    assert math.isnan(reading[3])
    assert np.isfinite(np.delete(reading, 3)).all()
    # an infinite torque reads as the full scale (20 N m), through the low-pass
    alpha = 1 - math.exp(-DT / TorqueSensorSpec().lowpass_time)
    assert reading[5] - sensor.offset[5] == pytest.approx(1 + 19 * alpha, abs=0.1)
    assert sensor.nan_inputs == 1
    after = sensor.read(np.ones(N), DT)
    assert np.isfinite(after).all() and sensor.nan_inputs == 1


@pytest.mark.parametrize(
    "fields",
    [
        {"lateral": {"offset_std": -0.1}},
        {"dorsal": {"drift_std": math.nan}},
        {"dorsal": {"drift_time": 0.0}},
        {"lateral": {"noise_std": math.inf}},
        {"lateral": {"unknown": 1.0}},
        {"lowpass_time": -0.01},
        {"stale_probability": 0.9},
        {"full_scale": 0.0},
        {"joint_bias": (0.0, math.nan)},
        {"joint_bias": (50.0,)},
        {"gain": 1.1},
    ],
)
def test_bad_spec_values_are_rejected(fields):
    with pytest.raises(ValidationError):
        TorqueSensorSpec.model_validate(fields)


def test_bad_use_is_a_clear_error():
    spec = TorqueSensorSpec()
    with pytest.raises(ValidationError):
        spec.stale_probability = 0.2  # frozen
    with pytest.raises(ValueError, match="joint_bias has 16 values for 8 joints"):
        TorqueSensor(spec, 8, LATERAL[:8])
    with pytest.raises(ValueError, match="lateral_mask"):
        TorqueSensor(spec, N, np.ones(N))
    sensor = TorqueSensor(spec, N, LATERAL)
    with pytest.raises(RuntimeError, match="reset"):
        sensor.read(np.zeros(N), DT)
    with pytest.raises(ValueError, match="non-negative"):
        sensor.reset(-1)
    sensor.reset(0)
    with pytest.raises(ValueError, match="shape"):
        sensor.read(np.zeros(N + 1), DT)
    for dt in (0.0, -DT, math.nan):
        with pytest.raises(ValueError, match="dt"):
            sensor.read(np.zeros(N), dt)
    assert np.isfinite(sensor.read(np.zeros(N), DT)).all()


def _fit_module():
    path = REPO / "bench" / "fit_torque_sensor.py"
    module_spec = importlib.util.spec_from_file_location("fit_torque_sensor", path)
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return module


def test_fit_on_the_robot_logs_recovers_the_defaults():
    """On the 8 compliant trials of the shipped database (the robot's logs, imported)."""
    from seasnake.common.trial_db import read_trials
    from seasnake.deploy import TRIAL_DB

    fit_module = _fit_module()
    trials = sorted(
        (t for t in read_trials(TRIAL_DB) if t.controller == "compliant"), key=lambda t: t.name
    )
    assert len(trials) == 8
    fit = fit_module.fit_torque_sensor(trials)
    fitted = TorqueSensorSpec.model_validate(fit_module.rounded_spec(fit["spec"]))
    default = TorqueSensorSpec()
    for kind in ("lateral", "dorsal"):
        for field in ("offset_std", "drift_std", "drift_time", "noise_std"):
            value = getattr(getattr(fitted, kind), field)
            expected = getattr(getattr(default, kind), field)
            assert value == pytest.approx(expected, rel=0.15, abs=0.005), (kind, field)
    np.testing.assert_allclose(fitted.joint_bias, default.joint_bias, atol=0.03)
    assert fitted.lowpass_time == pytest.approx(default.lowpass_time, rel=0.15)
    assert fitted.stale_probability == pytest.approx(default.stale_probability, abs=0.005)
    evidence = fit["evidence"]
    # the evidence behind the model's choices (see the module docstrings)
    dorsal = evidence["dorsal_fit"]
    assert dorsal["rms_relative_error"] < 0.5 * dorsal["rms_relative_error_without_lowpass"]
    assert evidence["lateral_offset_bend_correlation"][5] > 0.9  # joint 11 follows the tail
    assert evidence["lateral_offset_kurtosis"] < evidence["lateral_offset_kurtosis_ignoring_bend"]
    assert evidence["lateral_residual_fit"]["drift_std"] > 3 * dorsal["drift_std"]

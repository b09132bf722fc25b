"""Fit of the torque-sensor model (``seasnake.common.sim.torque_sensor``) to the robot's compliant
logs.

The defaults of :class:`~seasnake.common.sim.torque_sensor.TorqueSensorSpec` are this script's
output,
rounded (``spec`` in the JSON). Run it on the 8 compliant logs:

    .venv/bin/python bench/fit_torque_sensor.py [--logs DIR] [--json]

What the logs can and cannot tell apart, and what is therefore assumed:

- **Stale frames.** A reading identical in all 16 joints to the previous step's is a frame the
  robot did not refresh (the values are continuous, so exact repeats are not chance). Their
  share is ``stale_probability``; they are left out of every other statistic below.
- **Dorsal joints show the sensor nearly bare** (assumption: a flat floor puts little real load
  on them; the simulation's dorsal torques are ~0.01-0.04 N m). A trial's mean is the joint's
  offset in that trial; per joint, the mean over trials is its systematic bias and the spread
  around it (pooled, one degree of freedom per joint removed) is ``dorsal.offset_std``. Around
  the mean, the readings' variogram ``g(l) = E[(x_{k+l} - x_k)^2] / 2`` over lags 1..89 steps
  (one offline episode; a variogram needs no mean, so it is unbiased by the offset) is fitted
  with white noise plus an Ornstein-Uhlenbeck drift seen through a first-order low-pass: a pure
  OU (low-pass 0) fits it clearly worse, because the logged readings are smoother at lags of a
  few steps than an OU is. The low-pass is taken to be the measurement chain's (the
  series-elastic spring and the robot's filtering), so the sensor applies it to the true torque
  too; the logs alone cannot exclude that the drift process itself is smooth.
- **Lateral joints carry real load**: the skin (~ slope x commanded angle) and peg contacts.
  Per trial and joint, the reading at step k+1 is regressed on ``[1, angle commanded at k]``;
  the intercept is the trial's offset. The large lateral "offsets" (joint 11: -2.6 to +2.9 N m)
  follow the trial's mean tail bend (mean commanded angle of joints 13 and 15, correlation
  ~0.98 for joint 11): a load of the body's posture, not of the sensor. So per joint the
  intercepts are regressed on the tail bend across trials; the value at zero bend is the joint's
  bias and the pooled residual spread (two degrees of freedom per joint removed) is
  ``lateral.offset_std``. With the bend removed the pooled offsets are close to normal (their
  kurtosis is printed), so the law is a normal one.
- **Lateral drift and noise are taken equal to the dorsal fit** (assumption: every module has
  the same sensor). The lateral residuals after the angle term also hold the peg contacts and
  other loads: their std grows from the head to mid-body and falls again at the tail
  (``lateral_residual_std_per_joint``), as a joint's share of the body's load does, not as
  identical sensors would; the same variogram fit on them is printed as ``lateral_residual``
  evidence: an upper bound on the sensor's lateral drift, most of it load the simulation must
  make itself.
- **Joint 16** (the raised tail) is dorsal-kind, but its mean (-0.15 to -0.31 N m) is the real
  load of holding the tail up, which the simulation has; its bias is 0.
- **No quantisation**: the readings take continuous values (no common step divides them).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
COMPLIANT_LOGS = REPO.parent / "shared" / "data" / "hardware-trials" / "compliant"
CONTROL_DT = math.pi / 160
N_JOINTS = 16
LATERAL = np.arange(0, 15, 2)  # joints 1, 3, ..., 15 (0-based columns)
DORSAL = np.arange(1, 14, 2)  # joints 2, ..., 14 (16 holds the tail)
TAIL_BEND_JOINTS = np.array([12, 14])  # joints 13 and 15
VARIOGRAM_LAGS = np.arange(1, 90)  # one offline episode (89 steps)
REPORT_LAGS = (1, 2, 5, 10, 20, 40, 89, 178)


def fresh_rows(tau: np.ndarray) -> np.ndarray:
    """(steps,) bool: the reading differs from the previous step's in some joint (row 0: True)."""
    fresh = np.ones(len(tau), dtype=bool)
    fresh[1:] = (np.diff(tau, axis=0) != 0).any(axis=1)
    return fresh


def variogram(
    series: Sequence[np.ndarray], fresh: Sequence[np.ndarray], lags: Sequence[int]
) -> np.ndarray:
    """Pooled semivariogram of (steps, joints) series over pairs of fresh readings."""
    total = np.zeros(len(lags))
    count = np.zeros(len(lags))
    for x, ok in zip(series, fresh, strict=True):
        for i, lag in enumerate(lags):
            if lag >= len(x):
                continue
            pair = ok[:-lag] & ok[lag:]
            d = (x[lag:] - x[:-lag])[pair]
            total[i] += 0.5 * float(np.sum(d * d))
            count[i] += d.size
    return total / np.maximum(count, 1)


def _filtered_ou_rise(lags: np.ndarray, drift_steps: np.ndarray, lowpass_steps: np.ndarray):
    """1 - correlation at ``lags`` of an OU (time ``drift_steps``) after a first-order low-pass
    (time ``lowpass_steps``, 0 = none); arrays broadcast (candidates, lags)."""
    a = 1.0 / drift_steps
    with np.errstate(divide="ignore"):
        b = np.where(lowpass_steps > 0, 1.0 / np.maximum(lowpass_steps, 1e-12), np.inf)
    b = np.where(np.abs(b - a) < 1e-9 * a, b * (1 + 1e-6), b)
    plain = np.exp(-lags * a)
    finite_b = np.where(np.isfinite(b), b, 1.0)
    smooth = (finite_b * np.exp(-lags * a) - a * np.exp(-lags * finite_b)) / (finite_b - a)
    return 1.0 - np.where(np.isfinite(b), smooth, plain)


def fit_variogram(gamma: np.ndarray, lags: np.ndarray = VARIOGRAM_LAGS) -> dict[str, float]:
    """Least squares (relative error) of ``noise^2 + s^2 (1 - rho(l))`` over a grid of drift and
    low-pass times (steps); ``s`` is the drift's std as read (after the low-pass)."""
    drift_grid = np.arange(5.0, 400.0, 1.0)
    lowpass_grid = np.concatenate([[0.0], np.arange(0.25, 20.01, 0.25)])
    td, tf = np.meshgrid(drift_grid, lowpass_grid, indexing="ij")
    td, tf = td.ravel()[:, None], tf.ravel()[:, None]
    rise = _filtered_ou_rise(lags[None, :].astype(float), td, tf)  # (candidates, lags)
    w = 1.0 / gamma  # relative errors: the short lags count as much as the long ones
    y = gamma * w
    f = rise * w
    # two-parameter weighted least squares per candidate, [noise_var, drift_var] >= 0
    s11, s12, s22 = np.sum(w * w), np.sum(w * f, axis=1), np.sum(f * f, axis=1)
    r1, r2 = np.sum(w * y), np.sum(f * y, axis=1)
    det = s11 * s22 - s12 * s12
    noise_var = (r1 * s22 - s12 * r2) / det
    drift_var = (s11 * r2 - s12 * r1) / det
    no_noise = noise_var < 0
    noise_var = np.where(no_noise, 0.0, noise_var)
    drift_var = np.where(no_noise, r2 / s22, drift_var)
    drift_var = np.maximum(drift_var, 0.0)
    residual = np.sum((noise_var[:, None] * w + drift_var[:, None] * f - y) ** 2, axis=1)
    best = int(np.argmin(residual))
    plain = np.flatnonzero(tf[:, 0] == 0)
    best_plain = int(plain[np.argmin(residual[plain])])
    drift_steps, lowpass_steps = float(td[best, 0]), float(tf[best, 0])
    # the OU's own stationary variance: the low-pass keeps b / (a + b) of it
    a = 1.0 / drift_steps
    kept = 1.0 if lowpass_steps == 0 else (1.0 / lowpass_steps) / (a + 1.0 / lowpass_steps)
    return {
        "noise_std": math.sqrt(noise_var[best]),
        "drift_std_read": math.sqrt(drift_var[best]),
        "drift_std": math.sqrt(drift_var[best] / kept),
        "drift_time_s": drift_steps * CONTROL_DT,
        "lowpass_time_s": lowpass_steps * CONTROL_DT,
        "rms_relative_error": math.sqrt(residual[best] / len(lags)),
        "rms_relative_error_without_lowpass": math.sqrt(residual[best_plain] / len(lags)),
    }


def _kurtosis(values: np.ndarray) -> float:
    z = (values - values.mean()) / values.std()
    return float(np.mean(z**4))


def fit_torque_sensor(paths: Sequence[Path | str | Any]) -> dict[str, object]:
    """Fit the sensor model to the compliant logs at ``paths``: ``{"spec": ..., "evidence": ...}``
    where ``spec`` holds :class:`TorqueSensorSpec` fields (unrounded). An item may also be an
    imported :class:`~seasnake.common.trial_db.Trial` (e.g. from the shipped trial database)."""
    from seasnake.common.hardware_import import import_snake_file

    trials = [p if hasattr(p, "tau_ext") else import_snake_file(Path(p)) for p in paths]
    if len(trials) < 3:
        raise ValueError(f"the fit needs at least 3 compliant logs, got {len(trials)}")
    fresh = [fresh_rows(t.tau_ext) for t in trials]
    stale = sum(int((~f[1:]).sum()) for f in fresh) / sum(len(f) - 1 for f in fresh)

    # dorsal: per-trial means are offsets; the variogram is the drift and noise
    dorsal_means = np.array(
        [t.tau_ext[f][:, DORSAL].mean(axis=0) for t, f in zip(trials, fresh, strict=True)]
    )
    dorsal_bias = dorsal_means.mean(axis=0)
    dorsal_dev = dorsal_means - dorsal_bias
    n = len(trials)
    dorsal_offset_std = math.sqrt(np.sum(dorsal_dev**2) / (dorsal_dev.shape[1] * (n - 1)))
    dorsal_gamma = variogram([t.tau_ext[:, DORSAL] for t in trials], fresh, VARIOGRAM_LAGS)
    dorsal_fit = fit_variogram(dorsal_gamma)

    # lateral: regression on the commanded angle per trial, then the tail bend across trials
    intercepts = np.zeros((n, len(LATERAL)))
    slopes = np.zeros((n, len(LATERAL)))
    residuals = []
    for i, t in enumerate(trials):
        y = t.tau_ext[1:, LATERAL]
        res = np.zeros_like(y)
        for c, j in enumerate(LATERAL):
            x = np.column_stack([np.ones(len(y)), t.angles[:-1, j]])
            coef, *_ = np.linalg.lstsq(x, y[:, c], rcond=None)
            intercepts[i, c], slopes[i, c] = coef
            res[:, c] = y[:, c] - x @ coef
        residuals.append(res)
    bend = np.array([t.angles[:, TAIL_BEND_JOINTS].mean() for t in trials])
    design = np.column_stack([np.ones(n), bend])
    coef, *_ = np.linalg.lstsq(design, intercepts, rcond=None)  # (2, lateral joints)
    lateral_bias = coef[0]
    lateral_dev = intercepts - design @ coef
    lateral_offset_std = math.sqrt(np.sum(lateral_dev**2) / (lateral_dev.shape[1] * (n - 2)))
    bend_correlation = [float(np.corrcoef(bend, intercepts[:, c])[0, 1]) for c in range(8)]
    residual_fresh = [f[1:] for f in fresh]
    residual_fit = fit_variogram(variogram(residuals, residual_fresh, VARIOGRAM_LAGS))
    residual_report = variogram(residuals, residual_fresh, REPORT_LAGS)

    bias = np.zeros(N_JOINTS)
    bias[LATERAL] = lateral_bias
    bias[DORSAL] = dorsal_bias
    sensor_terms = {
        "drift_std": dorsal_fit["drift_std"],
        "drift_time": dorsal_fit["drift_time_s"],
        "noise_std": dorsal_fit["noise_std"],
    }
    spec = {
        "lateral": {"offset_std": lateral_offset_std, **sensor_terms},
        "dorsal": {"offset_std": dorsal_offset_std, **sensor_terms},
        "joint_bias": bias.tolist(),
        "lowpass_time": dorsal_fit["lowpass_time_s"],
        "stale_probability": stale,
    }
    evidence = {
        "logs": [t.name for t in trials],
        "steps": [t.steps for t in trials],
        "stale_share_per_log": [float((~f[1:]).mean()) for f in fresh],
        "dorsal_offsets_per_log": dorsal_means.tolist(),
        # a bias is systematic when it stands well beyond its standard error, offset_std/sqrt(n)
        "dorsal_bias_standard_error": dorsal_offset_std / math.sqrt(n),
        "dorsal_offset_kurtosis": _kurtosis(dorsal_dev.ravel()),
        "dorsal_variogram_sqrt": np.sqrt(
            variogram([t.tau_ext[:, DORSAL] for t in trials], fresh, REPORT_LAGS)
        ).tolist(),
        "dorsal_fit": dorsal_fit,
        "joint16_mean_per_log": [
            float(t.tau_ext[f][:, 15].mean()) for t, f in zip(trials, fresh, strict=True)
        ],
        "lateral_offsets_per_log": intercepts.tolist(),
        "lateral_slopes_per_log": slopes.tolist(),
        "tail_bend_per_log": bend.tolist(),
        "lateral_offset_bend_slope": coef[1].tolist(),
        "lateral_bias_standard_error": lateral_offset_std
        * math.sqrt(float(np.linalg.inv(design.T @ design)[0, 0])),
        "lateral_offset_bend_correlation": bend_correlation,
        "lateral_offset_std_ignoring_bend": float(
            math.sqrt(np.sum((intercepts - intercepts.mean(0)) ** 2) / (8 * (n - 1)))
        ),
        "lateral_offset_kurtosis_ignoring_bend": _kurtosis(
            (intercepts - intercepts.mean(0)).ravel()
        ),
        "lateral_offset_kurtosis": _kurtosis(lateral_dev.ravel()),
        "lateral_residual_std_per_joint": np.sqrt(
            np.mean([np.var(r, axis=0) for r in residuals], axis=0)
        ).tolist(),
        "lateral_residual_variogram_sqrt": np.sqrt(residual_report).tolist(),
        "lateral_residual_fit": residual_fit,
        "report_lags": list(REPORT_LAGS),
    }
    return {"spec": spec, "evidence": evidence}


def rounded_spec(spec: dict[str, object]) -> dict[str, object]:
    """The fit rounded the way the defaults are written (2 decimals; noise and stale share 3)."""

    def terms(kind: dict[str, float]) -> dict[str, float]:
        return {
            "offset_std": round(kind["offset_std"], 2),
            "drift_std": round(kind["drift_std"], 2),
            "drift_time": round(kind["drift_time"], 2),
            "noise_std": round(kind["noise_std"], 3),
        }

    return {
        "lateral": terms(spec["lateral"]),
        "dorsal": terms(spec["dorsal"]),
        "joint_bias": [round(b, 2) for b in spec["joint_bias"]],
        "lowpass_time": round(spec["lowpass_time"], 3),
        "stale_probability": round(spec["stale_probability"], 3),
    }


def _print(report: dict[str, object]) -> None:
    np.set_printoptions(precision=3, suppress=True, linewidth=120)
    print("spec (rounded: the TorqueSensorSpec defaults)")
    for key, value in report["spec"].items():
        print(f"  {key}: {value}")
    print("evidence")
    for key, value in report["evidence"].items():
        if isinstance(value, list) and value and isinstance(value[0], list):
            print(f"  {key}:")
            print("   ", str(np.array(value)).replace("\n", "\n    "))
        elif isinstance(value, dict):
            print(f"  {key}: " + ", ".join(f"{k}={v:.4g}" for k, v in value.items()))
        elif isinstance(value, list) and value and isinstance(value[0], float):
            print(f"  {key}: {np.array(value)}")
        else:
            print(f"  {key}: {value}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--logs", type=Path, default=COMPLIANT_LOGS)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    paths = sorted(args.logs.glob("*.snake"))
    if not paths:
        parser.error(f"no .snake logs in {args.logs}")
    fit = fit_torque_sensor(paths)
    report = {"spec": rounded_spec(fit["spec"]), "evidence": fit["evidence"]}
    if args.json:
        print(json.dumps({**report, "unrounded": fit["spec"]}))
    else:
        _print(report)


if __name__ == "__main__":
    main()

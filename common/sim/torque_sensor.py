"""The robot's series-elastic torque sensors as a measurement model of the simulated joint torques.

The simulation's joint torques are clean physics; the robot's were read through its sensors,
and the controller's shape forces (``F = tauD - J^T tau_ext``), hence the policy's states, saw
the readings. Per joint and control step::

    measured = lowpass(true + drift(t)) + offset + noise,   held at the last value when stale

and each term is there because the 8 compliant logs show it (fit and evidence:
``.venv/bin/python bench/fit_torque_sensor.py``; the defaults below are its output, rounded):

- ``offset`` = ``joint_bias[j]`` + a per-trial normal draw of ``offset_std``: every log has a
  constant offset per joint, part of it the same in every trial (joint 2: +0.29 N m, joint 10:
  -0.12, joint 5: -0.36) and part of it new in each trial (std 0.10 N m dorsal, 0.23 lateral).
  The large lateral "offsets" of the logs (joint 11: -2.6 to +2.9 N m) follow the trial's mean
  tail bend (correlation 0.98), so they are posture load, not sensor, and are regressed out;
  what remains is close to normal (kurtosis 4.1 over 64 values; 15.5 before the bend term).
- ``drift``: an Ornstein-Uhlenbeck process (std 0.13 N m, time constant 0.82 s = 42 steps) for
  the slow wander of the dorsal readings around their offset (they carry little real load).
- ``lowpass``: a first-order filter with time constant 0.069 s (3.5 steps), the measurement
  chain's smoothing. The dorsal readings' variogram over 1-89 steps fits a low-passed OU with
  white noise to 4 % rms, a plain OU only to 10 %; the lateral residuals say the same (1 %
  against 20 %). That the smoothing belongs to the sensor and not to the drift is assumed;
  because it is the sensor's, it filters the true torque as well.
- ``noise``: white, std 0.013 N m (dorsal fit; the lateral residuals give 0.022).
- stale frames: with probability ``stale_probability`` (0.045) a step repeats the previous
  reading of all joints, as 1.4-8.9 % of the logged steps do (identical in all 16 joints).
- no quantisation (the logged values are continuous); readings are clipped to ``full_scale``
  (the logs never exceed 7.4 N m, so this only keeps the filter's state finite).

Lateral drift and noise are those fitted on the dorsal joints (assumed: every module has the
same sensor). The lateral readings' residual around their torque-angle line is much larger
(std 0.4-1.2 N m, an OU-like fit of 0.99 N m over 1.0 s) but it is load, which the simulation
must make physically: it grows from the head (0.40 N m) to mid-body (1.17 at joint 9) and falls
again at the tail (0.43), as the share of the body and of the peg contacts a joint carries does,
while the sensors are the same in every module. Joint 16 (the raised tail) has bias 0: its
logged mean, -0.15 to -0.31 N m, is the real torque of holding the tail up.

Readings are clipped to ``full_scale`` (an infinite input reads as full scale); a NaN input
reads NaN at its joints, leaves their filter state as it was and counts in
``TorqueSensor.nan_inputs``, so one bad physics step cannot poison the rest of a trial.

A trial stays bit-reproducible from its seed: :meth:`TorqueSensor.reset` seeds a generator from
``SeedSequence(seed, spawn_key=(TORQUE_SENSOR_STREAM,))``, a stream apart from the arena's and
the gains' draws of the same seed. :meth:`TorqueSensor.read` uses noise pre-drawn in blocks, so
a step costs a few numpy operations on 16 floats.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

#: Spawn key of the sensor's random stream (distinct from every other use of a trial's seed).
TORQUE_SENSOR_STREAM = 0x7045
#: Control steps of noise drawn at a time.
NOISE_BLOCK_STEPS = 512

BiasValue = Annotated[float, Field(ge=-10.0, le=10.0)]

#: The robot's systematic per-joint offsets, N m (joints 1..16), from bench/fit_torque_sensor.py.
ROBOT_JOINT_BIAS: tuple[float, ...] = (
    0.23,
    0.29,
    -0.08,
    0.10,
    -0.36,
    0.05,
    -0.23,
    -0.18,
    0.10,
    -0.12,
    0.33,
    0.08,
    -0.08,
    0.15,
    0.01,
    0.0,
)


class SensorKindSpec(BaseModel):
    """Sensor terms of one joint kind (lateral or dorsal); all zero = no error."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    offset_std: float = Field(default=0.0, ge=0, le=10, description="N m, per-trial offset draw")
    drift_std: float = Field(default=0.0, ge=0, le=10, description="N m, OU stationary std")
    drift_time: float = Field(default=1.0, gt=0, le=3600, description="s, OU time constant")
    noise_std: float = Field(default=0.0, ge=0, le=10, description="N m, white noise per step")

    @property
    def is_zero(self) -> bool:
        return self.offset_std == 0 and self.drift_std == 0 and self.noise_std == 0


class TorqueSensorSpec(BaseModel):
    """Measurement model of the joint torque sensors (defaults: fitted to the robot's logs)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    enabled: bool = Field(default=True, description="False: readings are the true torques")
    lateral: SensorKindSpec = Field(
        default=SensorKindSpec(offset_std=0.23, drift_std=0.13, drift_time=0.82, noise_std=0.013)
    )
    dorsal: SensorKindSpec = Field(
        default=SensorKindSpec(offset_std=0.10, drift_std=0.13, drift_time=0.82, noise_std=0.013)
    )
    joint_bias: tuple[BiasValue, ...] = Field(
        default=ROBOT_JOINT_BIAS,
        description="N m, the same offset in every trial, one per joint; () for none",
    )
    lowpass_time: float = Field(
        default=0.069, ge=0, le=10, description="s, first-order filter; 0 = none"
    )
    stale_probability: float = Field(
        default=0.045, ge=0, le=0.5, description="chance a step repeats the previous reading"
    )
    full_scale: float = Field(default=20.0, gt=0, le=1e4, description="N m, readings clipped")

    @classmethod
    def ideal(cls) -> TorqueSensorSpec:
        """A perfect sensor: every term zero, so readings are the true torques."""
        return cls(
            lateral=SensorKindSpec(),
            dorsal=SensorKindSpec(),
            joint_bias=(),
            lowpass_time=0.0,
            stale_probability=0.0,
        )

    @property
    def is_ideal(self) -> bool:
        """No term changes a reading (disabled, or every term zero)."""
        return not self.enabled or (
            self.lateral.is_zero
            and self.dorsal.is_zero
            and not any(self.joint_bias)
            and self.lowpass_time == 0
            and self.stale_probability == 0
        )


class TorqueSensor:
    """The sensors of one snake: :meth:`reset` per trial, :meth:`read` once per control step."""

    def __init__(
        self, spec: TorqueSensorSpec | None, n_joints: int, lateral_mask: np.ndarray
    ) -> None:
        self.spec = spec if spec is not None else TorqueSensorSpec()
        mask = np.asarray(lateral_mask)
        if n_joints < 1 or mask.shape != (n_joints,) or mask.dtype != bool:
            raise ValueError(
                f"lateral_mask must be a bool array of shape ({n_joints},), got "
                f"{mask.dtype} {mask.shape}"
            )
        bias = self.spec.joint_bias
        if bias and len(bias) != n_joints:
            raise ValueError(
                f"joint_bias has {len(bias)} values for {n_joints} joints (give one per joint, "
                "or () for none)"
            )
        self.n_joints = n_joints
        self.lateral_mask = mask.copy()
        self.passthrough = self.spec.is_ideal
        #: readings whose input held a NaN torque (those joints read NaN, their state is kept)
        self.nan_inputs = 0
        lat, dor = self.spec.lateral, self.spec.dorsal

        def per_joint(field: str) -> np.ndarray:
            return np.where(mask, getattr(lat, field), getattr(dor, field)).astype(np.float64)

        self._bias = np.asarray(bias, dtype=np.float64) if bias else np.zeros(n_joints)
        self._offset_std = per_joint("offset_std")
        self._drift_std = per_joint("drift_std")
        self._drift_time = per_joint("drift_time")
        self._noise_std = per_joint("noise_std")
        self._full_scale = self.spec.full_scale
        self._stale_p = self.spec.stale_probability
        self._rng: np.random.Generator | None = None
        self._dt = math.nan
        self._rho = np.ones(n_joints)
        self._innovation = np.zeros(n_joints)
        self._alpha = 1.0
        self._offset = self._bias.copy()
        self._drift = np.zeros(n_joints)
        self._filtered = np.zeros(n_joints)
        self._last: np.ndarray | None = None
        self._started = False
        self._buffer = np.empty(n_joints)
        self._step_in_block = NOISE_BLOCK_STEPS

    @property
    def offset(self) -> np.ndarray:
        """(n_joints,) this trial's offsets, N m: the joints' bias plus the trial's draw."""
        return self._offset.copy()

    # ------------------------------------------------------------------ trial

    def reset(self, seed: int) -> None:
        """Start a trial: draw its offsets and the drift's start from ``seed`` (>= 0)."""
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"the sensor's seed must be a non-negative int, got {seed!r}")
        sequence = np.random.SeedSequence(int(seed), spawn_key=(TORQUE_SENSOR_STREAM,))
        self._rng = np.random.default_rng(sequence)
        start = self._rng.standard_normal((2, self.n_joints))
        self._offset = self._bias + self._offset_std * start[0]
        self._drift = self._drift_std * start[1]  # stationary start: no warm-up transient
        self._last = None
        self._started = False
        self._step_in_block = NOISE_BLOCK_STEPS
        self.nan_inputs = 0

    def _refill(self) -> None:
        rng = self._rng
        assert rng is not None
        normals = rng.standard_normal((NOISE_BLOCK_STEPS, 2, self.n_joints))
        self._shocks = normals[:, 0]
        self._drift_shocks = self._shocks * self._innovation
        self._offset_noise = normals[:, 1] * self._noise_std + self._offset
        self._stale = (rng.random(NOISE_BLOCK_STEPS) < self._stale_p).tolist()
        self._step_in_block = 0

    def _set_dt(self, dt: float) -> None:
        if (
            isinstance(dt, bool)
            or not isinstance(dt, int | float | np.floating)
            or not (math.isfinite(dt) and dt > 0)
        ):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        dt = float(dt)
        self._rho = np.exp(-dt / self._drift_time)
        self._innovation = self._drift_std * np.sqrt(1.0 - self._rho * self._rho)
        tau = self.spec.lowpass_time
        self._alpha = 1.0 if tau == 0 else 1.0 - math.exp(-dt / tau)
        self._dt = dt
        if self._step_in_block < NOISE_BLOCK_STEPS:  # a block drawn at another dt
            self._drift_shocks = self._shocks * self._innovation

    # ------------------------------------------------------------------- step

    def read(self, true_tau: np.ndarray, dt: float) -> np.ndarray:
        """The (n_joints,) readings of one control step of length ``dt`` s, for ``true_tau``."""
        x = np.asarray(true_tau, dtype=np.float64)
        if x.shape != (self.n_joints,):
            raise ValueError(f"true_tau must have shape ({self.n_joints},), got {x.shape}")
        if self.passthrough:
            return x.copy()
        if self._rng is None:
            raise RuntimeError("TorqueSensor.reset(seed) must be called before read()")
        if dt != self._dt:
            self._set_dt(dt)
        k = self._step_in_block
        if k == NOISE_BLOCK_STEPS:
            self._refill()
            k = 0
        self._step_in_block = k + 1
        buf = self._buffer
        fs = self._full_scale
        np.minimum(x, fs, out=buf)  # an infinite torque reads as the full scale
        np.maximum(buf, -fs, out=buf)
        nan_joints = None
        if math.isnan(buf.dot(buf)):  # bounded by the clip: NaN only from a NaN input
            nan_joints = np.isnan(buf)
            self.nan_inputs += 1
        drift = self._drift
        drift *= self._rho
        drift += self._drift_shocks[k]
        buf += drift
        filtered = self._filtered
        if nan_joints is not None:
            # a NaN input must not poison the filter: those joints hold their state this step
            buf[nan_joints] = filtered[nan_joints] if self._started else 0.0
        if self._started:
            buf -= filtered
            buf *= self._alpha
            filtered += buf
        else:
            filtered[:] = buf
            self._started = True
        last = self._last
        if last is not None and self._stale[k]:
            return last.copy()  # the frame was not refreshed; the sensor itself moved on
        out = filtered + self._offset_noise[k]
        if nan_joints is not None:
            out[nan_joints] = math.nan
        self._last = out
        return out.copy()

"""The SEA snake's decentralized shape-space controller, exactly as ``shape-control.md`` states it.

One :class:`ShapeController` holds one robot's controller state. Each control step takes the 16
measured joint torques and returns the commanded joint angles; in ``"compliant"`` mode the
windows' desired shape follows the admittance law, in ``"policy"`` mode it moves by the action
increments each window agent chose. The robot's quirks are kept on purpose, because the hardware
logs contain them (they are reproduced to ~1e-13):

- x starts at A = 2*A0 while the commanded shape (Ac, Oc) starts at A0 (first step uses A0);
- the Jacobian skips window 0 in the frequency columns (h'_0 = 0) and uses +amp (angles: -amp);
- the window shift tests l_0 from *before* the recomputation against the literal -0.333333333,
  shifts x, v and tauD but not (Ac, Oc) (they pick it up at the next step);
- module N is always commanded -pi/2.

Typical loop::

    ctrl = ShapeController()
    for tau in torques:                 # (N,) measured joint torques
        obs = ctrl.window_states(tau)   # (W, 7), what each window agent sees
        angles = ctrl.step(tau)         # (N,) commanded joint angles
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from seasnake.common.shape_params import ShapeParams

#: Step sizes of the window agents' shape increments.
A_STEP = 0.005
O_STEP = 0.012
#: The 9 actions (dA, dO): index 3*iA + iO with iA, iO = 0, 1, 2 for -, 0, +.
ACTION_INCREMENTS = np.array(
    [(dA, dO) for dA in (-A_STEP, 0.0, A_STEP) for dO in (-O_STEP, 0.0, O_STEP)]
)
ACTION_INCREMENTS.setflags(write=False)
#: The action that leaves the shape unchanged.
NO_CHANGE = 4
#: Smallest amplitude / spatial frequency an increment may lead to (the robot's limits).
_MIN_AMPLITUDE = 0.0
_MIN_FREQUENCY = 1.0 / 3.0
#: Clamp applied to every O_j after the update (in x itself).
FREQUENCY_FLOOR = 0.01
#: ACTION_INCREMENTS as Python floats, for the per-step update.
_INCREMENTS = [tuple(row) for row in ACTION_INCREMENTS.tolist()]


class ShapeController:
    """One robot's shape-space controller state and its control step."""

    def __init__(
        self,
        params: ShapeParams | None = None,
        mode: Literal["compliant", "policy"] = "compliant",
    ) -> None:
        if mode not in ("compliant", "policy"):
            raise ValueError(f"mode must be 'compliant' or 'policy', got {mode!r}")
        self.params = params if params is not None else ShapeParams()
        self.mode = mode
        p = self.params
        n, w = p.n_modules, p.n_windows
        self._s = np.arange(1, n + 1, dtype=np.float64) / n
        self._lateral = (np.arange(1, n + 1) % 2) == 1  # odd modules (1-based)
        self._M = np.array(p.M, dtype=np.float64)
        self._B = np.array(p.B, dtype=np.float64)
        self._K = np.array(p.K, dtype=np.float64)
        self._x_nom = p.nominal_shape()
        self._w = w
        self._lateral_rows = np.flatnonzero(self._lateral)
        self._s_lateral = self._s[self._lateral_rows][:, None]
        self._angles_template = np.zeros(n)
        self._phase_step = p.wT * p.dt
        self._states_template = np.zeros((w, 7))
        self._states_template[:, 5] = p.A0
        self._states_template[:, 6] = p.ws0
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Back to the spec's initial state (x at A = 2*A0, commanded shape at A0)."""
        p = self.params
        w = self._w
        self._a = [k / 3.0 - 2.0 / 3.0 for k in range(w + 1)]
        self._x = np.concatenate([np.full(w, 2.0 * p.A0), np.full(w, p.ws0)])
        self._v = np.zeros(2 * w)
        self._tau_d = np.array(p.tauD, dtype=np.float64)
        self._theta = 0.0
        self._phi = 0.0
        commanded = np.concatenate([np.full(w, p.A0), np.full(w, p.ws0)])
        self._Ac, self._Oc = commanded[:w], commanded[w:]
        self._step_count = 0
        self._force = np.zeros(2 * w)
        a = self._a
        # Initial windows: S_j = [a_j, a_{j+1}], P_j centred on a_j (half-gaps either side).
        p_left = [a[0] - (a[1] - a[0]) / 2]
        p_right = [a[0] + (a[1] - a[0]) / 2]
        for j in range(1, w):
            p_left.append(a[j] - (a[j] - a[j - 1]) / 2)
            p_right.append(a[j] + (a[j + 1] - a[j]) / 2)
        self._set_windows(p_left, p_right, a[:-1], a[1:])
        self._refresh_body()

    def set_desired_shape(self, amplitude: float, frequency: float) -> None:
        """Every window's desired shape x to (``amplitude``, ``frequency``): an exploring start
        for training, applied after :meth:`reset` (the first step commands it)."""
        if not (amplitude >= _MIN_AMPLITUDE and frequency >= _MIN_FREQUENCY):
            raise ValueError(
                f"desired shape ({amplitude}, {frequency}) is below the robot's limits "
                f"({_MIN_AMPLITUDE}, {_MIN_FREQUENCY})"
            )
        w = self._w
        self._x = np.concatenate([np.full(w, float(amplitude)), np.full(w, float(frequency))])

    def _set_windows(
        self, p_left: list[float], p_right: list[float], s_left: list[float], s_right: list[float]
    ) -> None:
        """Store the window edges as one (4W,) array: P left, P right, S left, S right."""
        self._edges = np.array([*p_left, *p_right, *s_left, *s_right])
        self._l0 = s_left[0]

    def _refresh_body(self) -> None:
        """Sample the body functions (indicators g, h, amp, wave) of the current state at the
        lateral modules, and derive from them the commanded angles and the next step's Jacobian.

        Only lateral rows are computed (dorsal angles and Jacobian rows are 0 by definition),
        with as few numpy calls as the formulas allow: at 16 x 24 values, each call's fixed cost
        is most of the controller's time. The values are those of the formulas as written in
        the spec, element by element (same operations in the same order)."""
        m = self.params.steepness
        w = self._w
        # one pass over the four window edges: P left/right, S left/right, all (L, W)
        z = m * (self._s_lateral - self._edges)
        e = np.exp(-np.abs(z))
        # numerically stable logistic: 1/(1+e) for z >= 0, e/(1+e) otherwise, e = exp(-|z|)
        sig = np.where(z >= 0, 1.0, e) / (1.0 + e)
        # (L, 2, W): [g, h] = [sig(P left) - sig(P right), sig(S left) - sig(S right)]
        rows = len(self._lateral_rows)
        quarters = sig.reshape(rows, 2, 2, w)
        gh = quarters[:, :, 0] - quarters[:, :, 1]
        g = gh[:, 0]
        amp = g @ self._Ac
        softplus = np.logaddexp(0.0, z[:, 2 * w :])
        ramps = softplus[:, :w] - softplus[:, w:]
        wave = ((self._Oc / m) * ramps).sum(axis=1)

        half_pi = math.pi / 2
        angles = self._angles_template.copy()
        angles[self._lateral_rows] = np.minimum(
            np.maximum(-amp * np.sin(wave - self._phi + half_pi), -half_pi), half_pi
        )
        angles[-1] = -half_pi
        self._angles = angles

        arg = wave + half_pi - self._phi
        factors = np.empty((rows, 2, 1))
        factors[:, 0, 0] = np.sin(arg)
        factors[:, 1, 0] = amp * np.cos(arg)
        # lateral rows of J: [g sin(arg) | h' amp cos(arg)], (L, 2, W) laid out as (L, 2W)
        lateral_J = (gh * factors).reshape(rows, 2 * w)
        # h'_0 = 0: the robot's code skips window 0 in the frequency columns
        lateral_J[:, w] = 0.0
        J = np.zeros((self.params.n_modules, 2 * w))
        J[self._lateral_rows] = lateral_J
        self._J = J
        self._J_T = J.T
        self._force_key: bytes | None = None  # the cached force belongs to the old state

    # ------------------------------------------------------------- read-only

    @property
    def x(self) -> np.ndarray:
        """Desired shape (A_0..A_{W-1}, O_0..O_{W-1}) after the last step (shift included)."""
        return self._x.copy()

    @property
    def v(self) -> np.ndarray:
        """Shape rate (compliant mode)."""
        return self._v.copy()

    @property
    def tau_d(self) -> np.ndarray:
        """Current desired shape force (it shifts with the windows)."""
        return self._tau_d.copy()

    @property
    def theta(self) -> float:
        """Phase (the logs' ``tmFreq``)."""
        return self._theta

    @property
    def phi(self) -> float:
        """Wave reference phase (set to theta at each window shift)."""
        return self._phi

    @property
    def boundaries(self) -> np.ndarray:
        """Window boundaries a_0..a_W."""
        return np.array(self._a)

    @property
    def commanded_shape(self) -> np.ndarray:
        """(Ac, Oc): the shape the angles and the Jacobian use."""
        return np.concatenate([self._Ac, self._Oc])

    @property
    def step_count(self) -> int:
        """Control steps taken since the last reset."""
        return self._step_count

    @property
    def angles(self) -> np.ndarray:
        """Last commanded angles (the initial state's angles before any step)."""
        return self._angles.copy()

    @property
    def force(self) -> np.ndarray:
        """Last shape force F (zeros before any step)."""
        return self._force.copy()

    @property
    def jacobian(self) -> np.ndarray:
        """Jacobian (N, 2W) of the shape function at the current state."""
        return self._J.copy()

    # ----------------------------------------------------------------- views

    def _check_torques(self, tau: np.ndarray) -> None:
        """Refuse torques of the wrong shape or with NaN/inf (flattened float64 ``tau``)."""
        if tau.shape != (self.params.n_modules,):
            raise ValueError(f"expected {self.params.n_modules} joint torques, got {tau.shape}")
        if not np.isfinite(tau).all():
            raise ValueError("joint torques must be finite (a NaN would corrupt the shape state)")

    def _shape_force(self, tau_ext: np.ndarray) -> np.ndarray:
        """F of the coming step (not to be mutated), cached per state and torques: a caller
        usually asks for the window states and then steps with the same torques."""
        tau = np.asarray(tau_ext, dtype=np.float64).reshape(-1)
        key = tau.tobytes()
        if key != self._force_key or tau.shape != (self.params.n_modules,):
            self._check_torques(tau)
            self._cached_force = self._tau_d - self._J_T @ tau
            self._force_key = key
        return self._cached_force

    def shape_force(self, tau_ext: np.ndarray) -> np.ndarray:
        """F = tauD - J^T tau_ext: the force the next step would use (no mutation)."""
        return self._shape_force(tau_ext).copy()

    def phase_fraction(self, step_number: int | None = None) -> float:
        """tau_mod = ((c dt) mod Ts) / Ts for step number c (default: the coming step)."""
        p = self.params
        c = self._step_count + 1 if step_number is None else step_number
        ts = p.gait_period
        return ((c * p.dt) % ts) / ts

    def window_states(self, tau_ext: np.ndarray) -> np.ndarray:
        """(W, 7) MDP states of the coming step: (tau_mod, A_j, O_j, F_j, F_{W+j}, A0, ws0)."""
        w = self._w
        force = self._shape_force(tau_ext)
        states = self._states_template.copy()  # columns 5, 6 (A0, ws0) already set
        states[:, 0] = self.phase_fraction()
        states[:, 1:3] = self._x.reshape(2, w).T
        states[:, 3:5] = force.reshape(2, w).T
        return states

    # ------------------------------------------------------------------ step

    def step(self, tau_ext: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        """One control step: 16 measured torques (and, in policy mode, W action indices 0..8)
        -> the commanded joint angles."""
        p = self.params
        w = self._w
        force = self._shape_force(tau_ext)

        # 2. desired-shape update
        if self.mode == "compliant":
            if actions is not None:
                raise ValueError("actions are only accepted in policy mode")
            acc = (force - self._B * self._v - self._K * (self._x - self._x_nom)) / self._M
            self._v = self._v + acc * p.dt
            self._x = self._x + self._v * p.dt
        else:
            self._x = self._apply_actions(actions)
        x = self._x
        np.maximum(x[w:], FREQUENCY_FLOOR, out=x[w:])
        self._theta += self._phase_step
        commanded = x.copy()
        self._Ac, self._Oc = commanded[:w], commanded[w:]

        # 3. boundaries from the commanded frequencies (Python floats: 6 scalar updates)
        a = self._a
        for j, frequency in enumerate(self._Oc.tolist()):
            a[j + 1] = a[j] + math.pi / frequency

        # 4. window shift, tested on l_0 before this step's recomputation
        if self._l0 > p.shift_threshold:
            a[0] = a[0] - abs(a[0]) - a[1]
            for vector in (x, self._v, self._tau_d):
                blocks = vector.reshape(2, w)
                blocks[:, 1:] = blocks[:, :-1].copy()
            self._phi = self._theta

        # 5. windows with the phase offset d
        d = self._theta / p.ws0
        p_left = [a[0] - math.pi / (2 * p.ws0) + d]
        p_left += [a[j - 1] + (a[j] - a[j - 1]) / 2 + d for j in range(1, w)]
        p_right = [a[j] + (a[j + 1] - a[j]) / 2 + d for j in range(w)]
        self._set_windows(
            p_left, p_right, [a[j] + d for j in range(w)], [a[j + 1] + d for j in range(w)]
        )

        # 6. commanded angles (and the Jacobian the next step will use)
        self._refresh_body()
        self._force = force
        self._step_count += 1
        return self._angles.copy()

    def _apply_actions(self, actions: np.ndarray | None) -> np.ndarray:
        """x + the chosen increments, skipping any that would cross the robot's limits."""
        w = self._w
        if actions is None:
            raise ValueError("policy mode needs one action index per window")
        index = np.asarray(actions).reshape(-1)
        if index.shape != (w,) or index.dtype.kind not in "iu":  # signed/unsigned integers
            raise ValueError(f"expected {w} integer action indices, got {index!r}")
        chosen = index.tolist()
        if not all(0 <= i < len(ACTION_INCREMENTS) for i in chosen):
            raise ValueError(
                f"action indices must be in 0..{len(ACTION_INCREMENTS) - 1}, got {index}"
            )
        # 2W scalar updates in Python floats: cheaper than numpy's per-call cost at this size
        x = self._x.tolist()
        for j, i in enumerate(chosen):
            d_amplitude, d_frequency = _INCREMENTS[i]
            amplitude, frequency = x[j] + d_amplitude, x[w + j] + d_frequency
            if not amplitude < _MIN_AMPLITUDE:
                x[j] = amplitude
            if not frequency < _MIN_FREQUENCY:
                x[w + j] = frequency
        return np.array(x)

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

from common.shape_params import ShapeParams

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
_FREQUENCY_FLOOR = 0.01


def _sigmoid(z: np.ndarray) -> np.ndarray:
    """Numerically stable logistic function (no overflow for the steep window edges)."""
    e = np.exp(-np.abs(z))
    return np.where(z >= 0, 1.0 / (1.0 + e), e / (1.0 + e))


def _softplus(z: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, z)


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
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Back to the spec's initial state (x at A = 2*A0, commanded shape at A0)."""
        p = self.params
        w = self._w
        self._a = np.arange(w + 1, dtype=np.float64) / 3.0 - 2.0 / 3.0
        self._x = np.concatenate([np.full(w, 2.0 * p.A0), np.full(w, p.ws0)])
        self._v = np.zeros(2 * w)
        self._tau_d = np.array(p.tauD, dtype=np.float64)
        self._theta = 0.0
        self._phi = 0.0
        self._Ac = np.full(w, p.A0)
        self._Oc = np.full(w, p.ws0)
        self._step_count = 0
        self._force = np.zeros(2 * w)
        a = self._a
        # Initial windows: S_j = [a_j, a_{j+1}], P_j centred on a_j (half-gaps either side).
        self._S = np.stack([a[:-1], a[1:]], axis=1)
        P = np.empty((w, 2))
        P[0] = (a[0] - (a[1] - a[0]) / 2, a[0] + (a[1] - a[0]) / 2)
        for j in range(1, w):
            P[j] = (a[j] - (a[j] - a[j - 1]) / 2, a[j] + (a[j + 1] - a[j]) / 2)
        self._P = P
        self._refresh_body()

    def _refresh_body(self) -> None:
        """Sample the body functions (indicators g, h, amp, wave) of the current state at the
        modules, and derive from them the commanded angles and the next step's Jacobian."""
        p = self.params
        m = p.steepness
        s = self._s[:, None]
        w = self._w
        # one pass over the four window edges: P left/right, S left/right, all (N, W)
        edges = np.concatenate([self._P[:, 0], self._P[:, 1], self._S[:, 0], self._S[:, 1]])
        z = m * (s - edges)
        sig = _sigmoid(z)
        g = sig[:, :w] - sig[:, w : 2 * w]
        h = sig[:, 2 * w : 3 * w] - sig[:, 3 * w :]
        amp = g @ self._Ac
        ramps = _softplus(z[:, 2 * w : 3 * w]) - _softplus(z[:, 3 * w :])
        wave = ((self._Oc / m) * ramps).sum(axis=1)

        angles = np.clip(-amp * np.sin(wave - self._phi + math.pi / 2), -math.pi / 2, math.pi / 2)
        angles[~self._lateral] = 0.0
        angles[-1] = -math.pi / 2
        self._angles = angles

        arg = wave + math.pi / 2 - self._phi
        J = np.zeros((p.n_modules, 2 * self._w))
        J[:, : self._w] = g * np.sin(arg)[:, None]
        h_prime = h.copy()
        h_prime[:, 0] = 0.0
        J[:, self._w :] = h_prime * (amp * np.cos(arg))[:, None]
        J[~self._lateral] = 0.0
        self._J = J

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
        return self._a.copy()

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

    def _torques(self, tau_ext: np.ndarray) -> np.ndarray:
        tau = np.asarray(tau_ext, dtype=np.float64).reshape(-1)
        if tau.shape != (self.params.n_modules,):
            raise ValueError(f"expected {self.params.n_modules} joint torques, got {tau.shape}")
        if not np.isfinite(tau).all():
            raise ValueError("joint torques must be finite (a NaN would corrupt the shape state)")
        return tau

    def shape_force(self, tau_ext: np.ndarray) -> np.ndarray:
        """F = tauD - J^T tau_ext: the force the next step would use (no mutation)."""
        return self._tau_d - self._J.T @ self._torques(tau_ext)

    def phase_fraction(self, step_number: int | None = None) -> float:
        """tau_mod = ((c dt) mod Ts) / Ts for step number c (default: the coming step)."""
        p = self.params
        c = self._step_count + 1 if step_number is None else step_number
        ts = p.gait_period
        return ((c * p.dt) % ts) / ts

    def window_states(self, tau_ext: np.ndarray) -> np.ndarray:
        """(W, 7) MDP states of the coming step: (tau_mod, A_j, O_j, F_j, F_{W+j}, A0, ws0)."""
        p = self.params
        w = self._w
        force = self.shape_force(tau_ext)
        states = np.empty((w, 7))
        states[:, 0] = self.phase_fraction()
        states[:, 1] = self._x[:w]
        states[:, 2] = self._x[w:]
        states[:, 3] = force[:w]
        states[:, 4] = force[w:]
        states[:, 5] = p.A0
        states[:, 6] = p.ws0
        return states

    # ------------------------------------------------------------------ step

    def step(self, tau_ext: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        """One control step: 16 measured torques (and, in policy mode, W action indices 0..8)
        -> the commanded joint angles."""
        p = self.params
        w = self._w
        force = self.shape_force(tau_ext)

        # 2. desired-shape update
        if self.mode == "compliant":
            if actions is not None:
                raise ValueError("actions are only accepted in policy mode")
            acc = (force - self._B * self._v - self._K * (self._x - self._x_nom)) / self._M
            self._v = self._v + acc * p.dt
            self._x = self._x + self._v * p.dt
        else:
            self._x = self._apply_actions(actions)
        self._x[w:] = np.maximum(self._x[w:], _FREQUENCY_FLOOR)
        self._theta += p.wT * p.dt
        self._Ac = self._x[:w].copy()
        self._Oc = self._x[w:].copy()

        # 3. boundaries from the commanded frequencies
        a = self._a
        for j in range(w):
            a[j + 1] = a[j] + math.pi / self._Oc[j]

        # 4. window shift, tested on l_0 before this step's recomputation
        if self._S[0, 0] > p.shift_threshold:
            a[0] = a[0] - abs(a[0]) - a[1]
            for vector in (self._x, self._v, self._tau_d):
                for block in (slice(0, w), slice(w, 2 * w)):
                    part = vector[block]
                    part[1:] = part[:-1].copy()
            self._phi = self._theta

        # 5. windows with the phase offset d
        d = self._theta / p.ws0
        self._S = np.stack([a[:-1] + d, a[1:] + d], axis=1)
        P = np.empty((w, 2))
        P[0, 0] = a[0] - math.pi / (2 * p.ws0) + d
        P[1:, 0] = a[:-2] + (a[1:-1] - a[:-2]) / 2 + d
        P[:, 1] = a[:-1] + (a[1:] - a[:-1]) / 2 + d
        self._P = P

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
        if index.shape != (w,) or not np.issubdtype(index.dtype, np.integer):
            raise ValueError(f"expected {w} integer action indices, got {index!r}")
        if np.any((index < 0) | (index >= len(ACTION_INCREMENTS))):
            raise ValueError(
                f"action indices must be in 0..{len(ACTION_INCREMENTS) - 1}, got {index}"
            )
        x = self._x.copy()
        delta = ACTION_INCREMENTS[index]
        new_a = x[:w] + delta[:, 0]
        new_o = x[w:] + delta[:, 1]
        x[:w] = np.where(new_a < _MIN_AMPLITUDE, x[:w], new_a)
        x[w:] = np.where(new_o < _MIN_FREQUENCY, x[w:], new_o)
        return x

"""The paper's per-window MDP on stored trials: actions, the shared reward, episodes, the score.

Each of the W windows is one agent. Its state at a control step is the 7-number state the
controller reports (:meth:`ShapeController.window_states`), its actions are 9 discrete shape
increments, and all windows share one reward from the robot's motion in the ground plane.
Offline episodes are cut from stored :class:`~seasnake.common.trial_db.Trial` records with exactly
the
indexing of ``shape-control.md`` (an episode of length L from start k0 needs steps k0..k0+L).

The score of a trial is gait cycles per metre (lower is better), as the released scoring did it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from seasnake.common.shape_control import A_STEP, ACTION_INCREMENTS, NO_CHANGE, O_STEP
from seasnake.common.trial_db import Trial

__all__ = [
    "ACTION_INCREMENTS",
    "A_STEP",
    "EPISODE_LENGTH",
    "NO_CHANGE",
    "N_ACTIONS",
    "O_STEP",
    "SCORE_OFFSET",
    "STATE_SIZE",
    "Episode",
    "EpisodeError",
    "action_index",
    "cut_episode",
    "cycles_per_metre",
    "ground_plane",
    "shared_reward",
    "valid_starts",
]

#: Half a gait cycle of control steps: the paper's offline episode length.
EPISODE_LENGTH = 89
#: A window's state: (tau_mod, A_j, O_j, F_j, F_{W+j}, A0, ws0).
STATE_SIZE = 7
#: A window's actions: the 9 shape increments (dA, dO).
N_ACTIONS = len(ACTION_INCREMENTS)
#: Control steps per gait cycle used by the released scoring (Ts/dt = 177.8).
SCORE_OFFSET = 177
#: Position coordinates spanning the ground plane (index 1 is height).
GROUND_PLANE = (0, 2)
REWARD_GAIN = 100.0


class EpisodeError(ValueError):
    """An episode that cannot be cut (out of range, or a needed position is missing)."""


@dataclass
class Episode:
    """One window's episode: states (L, 7) float64, actions (L,) int64, rewards (L,) float64.

    ``done`` is true only at the last step (t = L-1).
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def dones(self) -> np.ndarray:
        """(L,) bool: true only at the last step."""
        done = np.zeros(len(self), dtype=bool)
        done[-1:] = True
        return done


def action_index(a_sign: int, o_sign: int) -> int:
    """Index of the action with amplitude/frequency increment signs in {-1, 0, +1}."""
    return 3 * (a_sign + 1) + (o_sign + 1)


def ground_plane(positions: np.ndarray) -> np.ndarray:
    """The ground-plane coordinates (0 and 2) of (..., 3) positions."""
    return np.asarray(positions, dtype=np.float64)[..., list(GROUND_PLANE)]


def shared_reward(
    prev_pos: np.ndarray, pos: np.ndarray, origin: np.ndarray, squared: bool = True
) -> float:
    """r = tanh(100 (|X_t - X_0|^2 - |X_{t-1} - X_0|^2)) in the ground plane.

    ``squared=False`` uses plain distances (the paper's equation; the released code squared them).
    """
    origin = np.asarray(origin, dtype=np.float64)
    a, b = GROUND_PLANE
    # plain floats: this runs every control step, and numpy's per-call cost dominates at (3,)
    d = (np.asarray(pos, dtype=np.float64) - origin).tolist()
    d0 = (np.asarray(prev_pos, dtype=np.float64) - origin).tolist()
    now, before = d[a] * d[a] + d[b] * d[b], d0[a] * d0[a] + d0[b] * d0[b]
    if not squared:
        now, before = math.sqrt(now), math.sqrt(before)
    return float(math.tanh(REWARD_GAIN * (now - before)))


def cycles_per_metre(positions: np.ndarray, offset: int = SCORE_OFFSET) -> float:
    """1 / mean_i |X_{i+offset} - X_i| over the full 3-D positions (lower is better).

    Pairs with a missing (NaN) end are skipped; NaN when no pair is complete.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must be (n, 3), got {positions.shape}")
    if positions.shape[0] <= offset:
        return math.nan
    distances = np.linalg.norm(positions[offset:] - positions[:-offset], axis=1)
    distances = distances[np.isfinite(distances)]
    if distances.size == 0:
        return math.nan
    return float(1.0 / distances.mean())


def valid_starts(trial: Trial, length: int = EPISODE_LENGTH) -> np.ndarray:
    """Every start k0 whose episode (steps k0..k0+length) has all its positions."""
    if length < 1:
        raise ValueError("length must be >= 1")
    missing = np.isnan(trial.position).any(axis=1).astype(np.int64)
    span = length + 1
    if trial.steps < span:
        return np.zeros(0, dtype=np.int64)
    counts = np.convolve(missing, np.ones(span, dtype=np.int64), mode="valid")
    return np.flatnonzero(counts == 0).astype(np.int64)


def _grid_signs(start_value: float, targets: list[float], step: float) -> list[int]:
    """Per step, the sign of the one grid increment that tracks ``targets`` (0 within step/2).

    Plain Python floats: the same IEEE arithmetic as numpy, without its per-call overhead on
    this short sequential loop (it runs once per sampled episode in the replay server).
    """
    half = step / 2
    d = start_value
    signs = []
    for target in targets:
        delta = target - d
        sign = 0 if abs(delta) < half else (1 if delta > 0 else -1)
        d = d + sign * step
        signs.append(sign)
    return signs


def _discretized_actions(trial: Trial, window: int, start: int, length: int) -> np.ndarray:
    """a_t from the change of x_j made by step start+t, tracked on the discrete grid."""
    w = trial.params.n_windows
    before = trial.initial_shape if start == 0 else trial.desired_shape[start - 1]
    targets = trial.desired_shape[start : start + length]
    sign_a = _grid_signs(float(before[window]), targets[:, window].tolist(), A_STEP)
    sign_o = _grid_signs(float(before[w + window]), targets[:, w + window].tolist(), O_STEP)
    return np.array([action_index(a, o) for a, o in zip(sign_a, sign_o, strict=True)], np.int64)


def cut_episode(
    trial: Trial,
    window: int,
    start: int,
    length: int = EPISODE_LENGTH,
    squared: bool = True,
) -> Episode:
    """Window ``window``'s episode of ``length`` steps from step ``start`` of ``trial``.

    States are the stored window states at steps start..start+L-1; actions are the logged ones
    for learned-policy logs and otherwise the discretized desired-shape changes; rewards come from
    positions start..start+L. Raises :class:`EpisodeError` when out of range or a position is
    missing.
    """
    w = trial.params.n_windows
    if not 0 <= window < w:
        raise EpisodeError(f"window {window} out of range 0..{w - 1}")
    if length < 1:
        raise EpisodeError("length must be >= 1")
    if start < 0 or start + length > trial.steps - 1:
        raise EpisodeError(
            f"trial {trial.name!r} has {trial.steps} steps: an episode of {length} from step "
            f"{start} needs steps {start}..{start + length}"
        )
    positions = trial.position[start : start + length + 1]
    if np.isnan(positions).any():
        raise EpisodeError(
            f"trial {trial.name!r}: a position needed by the episode at {start} is missing"
        )
    states = trial.window_states[start : start + length, window].copy()
    if trial.logged_actions is not None:
        actions = trial.logged_actions[start : start + length, window].astype(np.int64)
    else:
        actions = _discretized_actions(trial, window, start, length)
    planar = ground_plane(positions)
    distance = np.linalg.norm(planar - planar[0], axis=1)
    progress = distance**2 if squared else distance
    rewards = np.tanh(REWARD_GAIN * np.diff(progress))
    return Episode(states=states, actions=actions, rewards=rewards)

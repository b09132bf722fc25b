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
from typing import Literal

import numpy as np

from seasnake.common.shape_control import (
    A_STEP,
    ACTION_INCREMENTS,
    FREQUENCY_FLOOR,
    NO_CHANGE,
    O_STEP,
)
from seasnake.common.trial_db import Trial

__all__ = [
    "ACTION_INCREMENTS",
    "A_STEP",
    "DEFAULT_LABELS",
    "DEFAULT_REWARD",
    "EPISODE_LENGTH",
    "LABEL_KINDS",
    "NO_CHANGE",
    "N_ACTIONS",
    "O_STEP",
    "REWARD_KINDS",
    "SCORE_OFFSET",
    "STATE_SIZE",
    "WINDOW_STATE_SCALE",
    "WINDOW_STATE_SHIFT",
    "Episode",
    "EpisodeError",
    "LabelKind",
    "RewardKind",
    "action_index",
    "cut_episode",
    "cycles_per_metre",
    "ground_plane",
    "progress_reward",
    "run_rewards",
    "shared_reward",
    "valid_starts",
    "window_shifts",
    "window_state_statistics",
]

#: The fixed input standardisation of the window policy, ``(state - shift) / scale``: the mean
#: and standard deviation of every window state in the shipped hardware trial database
#: (:func:`window_state_statistics`, checked against it by ``tests/test_window_mdp.py``), except
#: tau_mod, which is uniform on [0, 1), and the constants A0 and ws0, which are centred on their
#: value with scale 1 (they carry no information to a network; standardising them by a zero
#: spread would divide by zero).
WINDOW_STATE_SHIFT = (0.5, 1.688, 9.612, 3.794, -0.187, math.pi / 4, 3 * math.pi)
WINDOW_STATE_SCALE = (1 / math.sqrt(12), 0.3555, 1.754, 1.227, 2.043, 1.0, 1.0)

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
#: The reward definitions (``docs/results.md``, "The training signal"): ``progress`` is this
#: project's default, ``squared`` the released code's Eq. 11, ``distance`` the paper's text.
RewardKind = Literal["progress", "squared", "distance"]
REWARD_KINDS: tuple[str, ...] = ("progress", "squared", "distance")
DEFAULT_REWARD: RewardKind = "progress"
#: ``progress``: the direction of travel is the displacement over the last gait cycle.
DIRECTION_STEPS = SCORE_OFFSET
#: ``progress``: below this displacement (m) the direction is unknown and the reward is 0.
MIN_DIRECTION = 1e-3
#: How compliant-trial actions are labelled: ``resync`` compares each step's logged shape with
#: the one before it (the default); ``tracker`` is the released code's discrete tracker, which
#: never re-syncs to the logged shape.
LabelKind = Literal["resync", "tracker"]
LABEL_KINDS: tuple[str, ...] = ("resync", "tracker")
DEFAULT_LABELS: LabelKind = "resync"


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
    """The paper's Eq. 11, ``tanh(100 (|X_t - X_0|^2 - |X_{t-1} - X_0|^2))`` in the ground plane
    (the ``squared`` and ``distance`` reward kinds, with X_0 the episode's first position).

    ``squared=False`` uses plain distances (the paper's equation; the released code squared them).
    Not Markov in what a window sees: its value grows with the distance from X_0.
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


def progress_reward(prev_pos: np.ndarray, pos: np.ndarray, reference: np.ndarray) -> float:
    """``tanh(100 <X_t - X_{t-1}, u_t>)``: this step's progress along the direction of travel.

    ``u_t`` is the unit ground-plane vector from ``reference`` (the position one gait cycle
    before ``prev_pos``, or the run's first position when the run is younger than that) to
    ``prev_pos``; 0 when that displacement is under :data:`MIN_DIRECTION` metres (no direction
    yet) or unknown (a motion-capture dropout). The reward depends only on the last cycle's
    positions, not on where the episode began, so the same step earns the same reward in an
    89-step offline cut and in a 15-s online episode; a sum of rewards telescopes to the
    progress along the direction of travel, which is what the score (metres per gait cycle)
    measures.
    """
    a, b = GROUND_PLANE
    p0 = np.asarray(prev_pos, dtype=np.float64).tolist()
    p1 = np.asarray(pos, dtype=np.float64).tolist()
    ref = np.asarray(reference, dtype=np.float64).tolist()
    ux, uy = p0[a] - ref[a], p0[b] - ref[b]
    norm = math.hypot(ux, uy)
    if not norm >= MIN_DIRECTION:
        return 0.0
    along = ((p1[a] - p0[a]) * ux + (p1[b] - p0[b]) * uy) / norm
    return float(math.tanh(REWARD_GAIN * along))


def run_rewards(positions: np.ndarray, first: int, last: int, kind: RewardKind) -> np.ndarray:
    """Rewards of the transitions k -> k+1 for k = first..last-1 of one run's positions
    ``(n, 3)`` (a trial from its first step, or an online episode from its reset).

    ``progress`` (the default) is :func:`progress_reward`, its reference
    ``positions[max(k - DIRECTION_STEPS, 0)]``; ``squared``/``distance`` are
    :func:`shared_reward` with the origin at ``positions[first]`` (the episode's start).
    Vectorised; equal to the per-step functions to rounding (tested).
    """
    if kind not in REWARD_KINDS:
        raise ValueError(f"unknown reward kind {kind!r}; known: {', '.join(REWARD_KINDS)}")
    planar = ground_plane(positions)
    steps = np.arange(first, last)
    now, before = planar[steps + 1], planar[steps]
    if kind == "progress":
        reference = planar[np.maximum(steps - DIRECTION_STEPS, 0)]
        direction = before - reference
        norm = np.linalg.norm(direction, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            along = np.einsum("ij,ij->i", now - before, direction) / norm
        rewards = np.tanh(REWARD_GAIN * along)
        return np.where(norm >= MIN_DIRECTION, rewards, 0.0)
    distance = np.linalg.norm(planar[first : last + 1] - planar[first], axis=1)
    progress = distance**2 if kind == "squared" else distance
    return np.tanh(REWARD_GAIN * np.diff(progress))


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


def window_state_statistics(trials: list[Trial]) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation ``(7,)`` of every window state of ``trials``."""
    states = np.concatenate([t.window_states.reshape(-1, STATE_SIZE) for t in trials])
    return states.mean(axis=0), states.std(axis=0)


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
    """The ``tracker`` labels: per step, the sign of the one grid increment that tracks
    ``targets`` (0 within step/2), from a discrete shape that never re-syncs to the targets."""
    half = step / 2
    d = start_value
    signs = []
    for target in targets:
        delta = target - d
        sign = 0 if abs(delta) < half else (1 if delta > 0 else -1)
        d = d + sign * step
        signs.append(sign)
    return signs


def window_shifts(trial: Trial) -> np.ndarray:
    """``(n,)`` bool: the steps at which the controller shifted its windows (step 4 of
    ``shape-control.md``), replayed from the logged shape and phase alone.

    The shift test needs only the first boundary a_0, the first window's commanded frequency
    (O_0 is never changed by a shift) and the phase, so the boundary recursion is exact.
    """
    p = trial.params
    w = p.n_windows
    a0 = -2.0 / 3.0
    offset = 0.0
    frequencies = trial.desired_shape[:, w].tolist()
    phases = trial.phase.tolist()
    shifts = np.zeros(trial.steps, dtype=bool)
    for k in range(trial.steps):
        l0 = a0 + offset
        a1 = a0 + math.pi / max(frequencies[k], FREQUENCY_FLOOR)
        if l0 > p.shift_threshold:
            shifts[k] = True
            a0 = a0 - abs(a0) - a1
        offset = phases[k] / p.ws0
    return shifts


def _shape_changes(trial: Trial, window: int, start: int, length: int) -> np.ndarray:
    """``(L, 2)`` the (A, O) change the controller made to window ``window``'s own shape at
    each step start..start+L-1: the logged shape after the step minus the one before it.

    At a window shift the shape moves one window toward the tail, so window j's own change is
    found one place further on (x_{j+1} after minus x_j before); the tail window's value is
    dropped by the shift, so its change at a shift step is unknown and taken as 0.
    """
    w = trial.params.n_windows
    before = np.vstack([trial.initial_shape[None], trial.desired_shape[:-1]])
    after = trial.desired_shape
    rows = slice(start, start + length)
    shifted = window_shifts(trial)[rows]
    changes = np.empty((length, 2))
    for c, column in enumerate((window, w + window)):
        own = after[rows, column] - before[rows, column]
        if window + 1 < w:
            moved = after[rows, column + 1] - before[rows, column]
        else:
            moved = np.zeros(length)
        changes[:, c] = np.where(shifted, moved, own)
    return changes


def _step_signs(changes: np.ndarray, step: float) -> np.ndarray:
    """The ``resync`` labels: sign of each change, 0 when under half an increment."""
    return np.where(np.abs(changes) < step / 2, 0, np.sign(changes)).astype(np.int64)


def _discretized_actions(
    trial: Trial, window: int, start: int, length: int, labels: LabelKind = DEFAULT_LABELS
) -> np.ndarray:
    """a_t: the increment closest in sign to the change of x_j made by step start+t."""
    if labels == "resync":
        changes = _shape_changes(trial, window, start, length)
        sign_a = _step_signs(changes[:, 0], A_STEP)
        sign_o = _step_signs(changes[:, 1], O_STEP)
        return 3 * (sign_a + 1) + (sign_o + 1)
    if labels != "tracker":
        raise ValueError(f"unknown label kind {labels!r}; known: {', '.join(LABEL_KINDS)}")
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
    reward: RewardKind = DEFAULT_REWARD,
    labels: LabelKind = DEFAULT_LABELS,
) -> Episode:
    """Window ``window``'s episode of ``length`` steps from step ``start`` of ``trial``.

    States are the stored window states at steps start..start+L-1; actions are the logged ones
    for learned-policy logs and otherwise the labelled desired-shape changes (``labels``);
    rewards (``reward``, :func:`run_rewards`) come from positions start..start+L, and for
    ``progress`` from the gait cycle before them. Raises :class:`EpisodeError` when out of
    range or a needed position is missing.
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
    if np.isnan(trial.position[start : start + length + 1]).any():
        raise EpisodeError(
            f"trial {trial.name!r}: a position needed by the episode at {start} is missing"
        )
    states = trial.window_states[start : start + length, window].copy()
    if trial.logged_actions is not None:
        actions = trial.logged_actions[start : start + length, window].astype(np.int64)
    else:
        actions = _discretized_actions(trial, window, start, length, labels)
    history = max(0, start - DIRECTION_STEPS) if reward == "progress" else start
    run = trial.position[history : start + length + 1]
    rewards = run_rewards(run, start - history, start - history + length, reward)
    return Episode(states=states, actions=actions, rewards=rewards)

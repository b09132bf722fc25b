"""The paper's MDP on stored trials: actions, reward, episodes (hand-checked) and the score."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seasnake.common.shape_params import ShapeParams
from seasnake.common.trial_db import Trial
from seasnake.common.window_mdp import (
    ACTION_INCREMENTS,
    NO_CHANGE,
    EpisodeError,
    action_index,
    cut_episode,
    cycles_per_metre,
    shared_reward,
    valid_starts,
)


def test_action_table() -> None:
    assert ACTION_INCREMENTS.shape == (9, 2)
    assert tuple(ACTION_INCREMENTS[NO_CHANGE]) == (0.0, 0.0)
    assert tuple(ACTION_INCREMENTS[0]) == (-0.005, -0.012)
    assert tuple(ACTION_INCREMENTS[8]) == (0.005, 0.012)
    assert tuple(ACTION_INCREMENTS[3 * 2 + 0]) == (0.005, -0.012)
    assert action_index(1, -1) == 6 and action_index(0, 0) == NO_CHANGE


def test_score_of_a_straight_line() -> None:
    step = np.array([0.003, 0.0004, -0.001])  # per control step, height included (3-D score)
    positions = np.arange(500)[:, None] * step
    expected = 1.0 / (177 * np.linalg.norm(step))
    assert cycles_per_metre(positions) == pytest.approx(expected, rel=1e-12)
    positions[100:150] = np.nan  # dropouts skip pairs; a line keeps its score
    assert cycles_per_metre(positions) == pytest.approx(expected, rel=1e-12)


def test_score_with_known_pairs_and_a_dropout() -> None:
    positions = np.zeros((180, 3))
    positions[177] = (1.0, 0.0, 0.0)
    positions[178] = (0.0, 2.0, 0.0)  # height counts in the score
    positions[179] = (0.0, 0.0, 3.0)
    assert cycles_per_metre(positions) == pytest.approx(1 / 2.0)  # mean of 1, 2, 3
    positions[2] = np.nan  # drops the pair (2, 179)
    assert cycles_per_metre(positions) == pytest.approx(1 / 1.5)
    assert math.isnan(cycles_per_metre(np.zeros((177, 3))))  # no pair at all
    assert math.isnan(cycles_per_metre(np.full((300, 3), np.nan)))


def test_shared_reward_uses_the_ground_plane() -> None:
    origin = np.array([1.0, 0.3, 1.0])
    prev = np.array([1.1, 9.0, 1.0])  # height (index 1) is ignored
    now = np.array([1.0, -4.0, 1.2])
    assert shared_reward(prev, now, origin) == pytest.approx(math.tanh(100 * (0.04 - 0.01)))
    assert shared_reward(prev, now, origin, squared=False) == pytest.approx(
        math.tanh(100 * (0.2 - 0.1))
    )


def _hand_trial(n: int = 6, logged: bool = False) -> Trial:
    params = ShapeParams()
    desired = np.zeros((n, 12))
    desired[:, 1] = [1.0, 1.004, 1.0074, 0.9949, 0.99, 0.99]  # A_1 after each step
    desired[:, 7] = [9.0, 9.0, 9.03, 9.0185, 9.0, 9.0]  # O_1 after each step
    position = np.zeros((n, 3))
    position[1] = (0.0, 0.7, 0.0)
    position[2] = (0.01, 5.0, 0.0)
    position[3] = (0.01, 0.0, 0.02)
    position[4] = (0.0, 0.0, 0.01)
    position[5] = np.nan
    states = np.arange(n * 6 * 7, dtype=np.float64).reshape(n, 6, 7)
    return Trial(
        name="hand",
        source="sim",
        controller="learned" if logged else "compliant",
        params=params,
        tau_ext=np.zeros((n, 16)),
        shape_force=np.zeros((n, 12)),
        angles=np.zeros((n, 16)),
        phase=np.zeros(n),
        position=position,
        desired_shape=desired,
        initial_shape=np.zeros(12),
        window_states=states,
        logged_actions=np.full((n, 6), 3, dtype=np.int64) if logged else None,
    )


def test_hand_checked_episode_with_the_released_codes_definitions() -> None:
    trial = _hand_trial()
    episode = cut_episode(trial, window=1, start=1, length=3, reward="squared", labels="tracker")
    np.testing.assert_array_equal(episode.states, trial.window_states[1:4, 1])
    # A: d=1.0 -> +0.004 (>= half step: +) d=1.005 -> +0.0024 (< half: 0) -> -0.0101 (-)
    # O: d=9.0 -> 0 (0) -> +0.03 (+) d=9.012 -> +0.0065 (+)
    assert episode.actions.tolist() == [3 * 2 + 1, 3 * 1 + 2, 3 * 0 + 2]
    assert episode.actions.dtype == np.int64
    # squared ground-plane distances to p(1): 0, 1e-4, 5e-4, 1e-4
    expected = [math.tanh(100 * 1e-4), math.tanh(100 * 4e-4), math.tanh(-100 * 4e-4)]
    np.testing.assert_allclose(episode.rewards, expected, rtol=1e-12)
    assert len(episode) == 3 and episode.dones.tolist() == [False, False, True]


def test_hand_checked_episode_with_the_default_definitions() -> None:
    trial = _hand_trial()
    episode = cut_episode(trial, window=1, start=1, length=3)
    # resync: each step's own change. A: +0.004 (>= half step: +), +0.0034 (+), -0.0125 (-)
    # O: 0 (0), +0.03 (+), -0.0115 (-); the tracker gave 0 and + for the second step
    assert episode.actions.tolist() == [3 * 2 + 1, 3 * 2 + 2, 3 * 0 + 0]
    # progress along the direction from p(0) (reference, a run younger than a cycle) to p(t):
    # t=1: p(1) - p(0) has no ground displacement -> 0; t=2: u = (0.01, 0) from p(0), the step
    # (0, 0.02) is across it -> 0; t=3: u = (0.01, 0.02)/|.|, step (-0.01, -0.01)
    u = np.array([0.01, 0.02]) / math.hypot(0.01, 0.02)
    expected = [0.0, 0.0, math.tanh(100 * float(np.dot([-0.01, -0.01], u)))]
    np.testing.assert_allclose(episode.rewards, expected, rtol=1e-12, atol=1e-15)
    episode = cut_episode(trial, window=1, start=1, length=3, reward="distance")
    expected = [math.tanh(100 * 0.01), math.tanh(100 * (math.hypot(0.01, 0.02) - 0.01))]
    np.testing.assert_allclose(episode.rewards[:2], expected, rtol=1e-12)


def test_first_step_episode_starts_from_the_initial_shape() -> None:
    trial = _hand_trial()
    episode = cut_episode(trial, window=1, start=0, length=1)
    # from initial x (0, 0) to (1.0, 9.0): one + increment on each
    assert episode.actions.tolist() == [8]


def test_learned_trials_use_their_logged_actions() -> None:
    episode = cut_episode(_hand_trial(logged=True), window=4, start=0, length=4)
    assert episode.actions.tolist() == [3, 3, 3, 3]


def test_episode_errors_and_valid_starts() -> None:
    trial = _hand_trial()
    with pytest.raises(
        EpisodeError, match=r"6 steps: an episode of 3 from step 3 needs steps 3\.\.6"
    ):
        cut_episode(trial, window=0, start=3, length=3)
    with pytest.raises(EpisodeError, match="missing"):
        cut_episode(trial, window=0, start=1, length=4)
    with pytest.raises(EpisodeError, match="window 6"):
        cut_episode(trial, window=6, start=0, length=1)
    with pytest.raises(EpisodeError):
        cut_episode(trial, window=0, start=-1, length=1)
    assert valid_starts(trial, length=3).tolist() == [0, 1]
    assert valid_starts(trial, length=1).tolist() == [0, 1, 2, 3]
    assert valid_starts(trial, length=10).tolist() == []

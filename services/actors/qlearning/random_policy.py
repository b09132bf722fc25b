"""The seed's baseline: a uniformly random joint action every iteration, no learning."""

from __future__ import annotations

import numpy as np


class RandomPolicy:
    def __init__(self, n_actions: int, rng: np.random.Generator) -> None:
        self.n_actions = n_actions
        self.rng = rng

    def act(self, obs: np.ndarray) -> int:
        return int(self.rng.integers(self.n_actions))

    def greedy(self, obs: np.ndarray) -> int:
        return self.act(obs)

    def update(self, obs: np.ndarray, action: int, reward: float, next_obs: np.ndarray) -> float:
        return 0.0

    @property
    def n_features(self) -> int:
        return 0

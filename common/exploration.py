"""Exploration noise of DDPG/TD3's acting side: the behaviour is ``mu(s) + noise``, clipped.

Gaussian noise (TD3) or an Ornstein-Uhlenbeck process (the DDPG paper's temporally correlated
noise, theta 0.15); ``sigma`` is a fraction of the action box's half-range, so one setting fits
any bounded ``Box``. Shared by the exploring ``env`` actors and the in-process reference loop.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, Field

from seasnake.common.deterministic_actor import DeterministicActor


class ExplorationSettings(BaseModel):
    """How an exploring actor perturbs the deterministic policy (TD3's defaults)."""

    noise: Literal["gaussian", "ou"] = Field(
        default="gaussian", description="gaussian (TD3) or ou (Ornstein-Uhlenbeck, DDPG paper)"
    )
    sigma: float = Field(
        default=0.1, ge=0, description="noise std, as a fraction of the action half-range"
    )
    ou_theta: float = Field(default=0.15, ge=0, description="ou: mean reversion rate")
    random_steps: int = Field(
        default=1000, ge=0, description="uniformly random actions for an actor's first steps"
    )
    max_steps_per_update: float | None = Field(
        default=None,
        gt=0,
        description="pace: an actor past random_steps + this x the learner's version waits for "
        "newer weights (None: never waits). 1 actor: 1.0 keeps one update per env step; "
        "N actors: 1/N each",
    )

    def make_noise(
        self, action_dim: int, rng: np.random.Generator
    ) -> GaussianNoise | OrnsteinUhlenbeckNoise:
        if self.noise == "ou":
            return OrnsteinUhlenbeckNoise(action_dim, self.sigma, rng, theta=self.ou_theta)
        return GaussianNoise(action_dim, self.sigma, rng)


class GaussianNoise:
    """Independent ``N(0, sigma^2)`` per step and dimension (TD3's exploration)."""

    def __init__(self, action_dim: int, sigma: float, rng: np.random.Generator) -> None:
        self.action_dim, self.sigma, self.rng = action_dim, sigma, rng

    def reset(self) -> None:
        """Nothing to forget between episodes."""

    def __call__(self) -> np.ndarray:
        return self.rng.normal(0.0, self.sigma, self.action_dim).astype(np.float32)


class OrnsteinUhlenbeckNoise:
    """Temporally correlated noise ``x += theta (mu - x) dt + sigma sqrt(dt) N(0, 1)`` (the DDPG
    paper's, theta 0.15, sigma 0.2), reset to ``mu`` at each episode's start."""

    def __init__(
        self,
        action_dim: int,
        sigma: float,
        rng: np.random.Generator,
        theta: float = 0.15,
        dt: float = 1.0,
        mu: float = 0.0,
    ) -> None:
        self.action_dim, self.sigma, self.rng = action_dim, sigma, rng
        self.theta, self.dt, self.mu = theta, dt, mu
        self.state = np.full(action_dim, mu, dtype=np.float64)

    def reset(self) -> None:
        self.state[:] = self.mu

    def __call__(self) -> np.ndarray:
        drift = self.theta * (self.mu - self.state) * self.dt
        shock = self.sigma * np.sqrt(self.dt) * self.rng.normal(size=self.action_dim)
        self.state = self.state + drift + shock
        return self.state.astype(np.float32)


def exploring_action(
    actor: DeterministicActor,
    obs: np.ndarray,
    noise: GaussianNoise | OrnsteinUhlenbeckNoise,
    low: np.ndarray,
    high: np.ndarray,
) -> np.ndarray:
    """``clip(mu(s) + noise * half-range, low, high)``: the exploring actors' behaviour."""
    half = (np.asarray(high) - np.asarray(low)) / 2
    action = actor.act(obs) + noise() * half
    return np.clip(action, low, high).astype(np.float32)

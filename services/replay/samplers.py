"""Samplers: which items a sample request gets (Reverb's sampler, separate from the tables).

- :class:`UniformEpisodeSampler`: a trial uniformly among those matching the filter (and long
  enough), then a start uniformly among that trial's valid starts (the paper: "a random start in
  a random trial"); a named (trial, window, start) is the deterministic form. With no window,
  each draw yields the episodes of *all* windows at that (trial, start), window 0 first.
- :class:`UniformTransitionSampler`: transitions uniformly, with replacement, from the index.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from seasnake.common.messages.replay import EpisodeRequest, TransitionRequest
from seasnake.services.replay.index import SampleError, TransitionIndex, TrialIndex

if TYPE_CHECKING:
    from seasnake.common.trial_db import Trial
    from seasnake.common.window_mdp import Episode


@dataclass(frozen=True)
class EpisodeKey:
    """Names one episode: the deterministic form of a sample."""

    trial: str
    window: int
    start: int


@dataclass
class EpisodeSample:
    keys: list[EpisodeKey]
    episodes: list[Episode]

    def arrays(self, length: int) -> dict[str, np.ndarray]:
        """The reply arrays: states (K, L, 7), actions (K, L), rewards (K, L)."""
        count = len(self.episodes)
        if count == 0:
            return {
                "states": np.zeros((0, length, 7)),
                "actions": np.zeros((0, length), dtype=np.int64),
                "rewards": np.zeros((0, length)),
            }
        return {
            "states": np.stack([e.states for e in self.episodes]).astype(np.float64, copy=False),
            "actions": np.stack([e.actions for e in self.episodes]).astype(np.int64, copy=False),
            "rewards": np.stack([e.rewards for e in self.episodes]).astype(np.float64, copy=False),
        }


class UniformEpisodeSampler:
    """Uniform over trials, then uniform over the trial's valid starts."""

    def __init__(self, max_bytes: int | None = None) -> None:
        self.max_bytes = max_bytes

    def choose(
        self, trials: TrialIndex, request: EpisodeRequest, rng: np.random.Generator
    ) -> list[EpisodeKey]:
        if request.trial is not None or request.start is not None:
            return self._named(trials, request)
        candidates = [
            trial
            for trial in trials.select(request.source, request.controller)
            if len(trials.valid_starts(trial, request.length))
        ]
        if not candidates:
            raise SampleError(
                f"no trial matches source={request.source} controller={request.controller}"
                f" with a complete episode of length {request.length}"
            )
        keys: list[EpisodeKey] = []
        for _ in range(request.count):
            trial = candidates[int(rng.integers(len(candidates)))]
            starts = trials.valid_starts(trial, request.length)
            start = int(starts[int(rng.integers(len(starts)))])
            keys.extend(EpisodeKey(trial.name, w, start) for w in self._windows(trial, request))
        return keys

    def _named(self, trials: TrialIndex, request: EpisodeRequest) -> list[EpisodeKey]:
        if request.trial is None or request.start is None:
            raise SampleError("the deterministic form needs both trial and start")
        trial = trials.get(request.trial)
        return [EpisodeKey(trial.name, w, request.start) for w in self._windows(trial, request)]

    @staticmethod
    def _windows(trial: Trial, request: EpisodeRequest) -> list[int]:
        n_windows = int(trial.params.n_windows)
        if request.window is None:
            return list(range(n_windows))
        if request.window >= n_windows:
            raise SampleError(f"window {request.window} out of range (0..{n_windows - 1})")
        return [request.window]

    def cut(self, trials: dict[str, Trial], keys: list[EpisodeKey], length: int) -> EpisodeSample:
        """Cut the chosen episodes with the project's one cutter
        (``seasnake.common.window_mdp``)."""
        from seasnake.common.window_mdp import EpisodeError, cut_episode

        reply_bytes = len(keys) * length * (7 + 1 + 1) * 8
        if self.max_bytes is not None and reply_bytes > self.max_bytes:
            raise SampleError(
                f"{len(keys)} episodes of {length} steps ({reply_bytes} bytes) exceed"
                f" {self.max_bytes} bytes: ask for fewer"
            )

        episodes = []
        for key in keys:
            try:
                episodes.append(cut_episode(trials[key.trial], key.window, key.start, length))
            except EpisodeError as exc:
                raise SampleError(str(exc)) from None
        return EpisodeSample(keys, episodes)


class UniformTransitionSampler:
    """Uniform transitions with replacement from the (filtered) online index."""

    def __init__(self, max_bytes: int | None = None) -> None:
        self.max_bytes = max_bytes

    def sample(
        self, index: TransitionIndex, request: TransitionRequest, rng: np.random.Generator
    ) -> dict[str, np.ndarray]:
        return index.sample(
            request.count, rng, request.env_id, request.actor_kind, max_bytes=self.max_bytes
        )

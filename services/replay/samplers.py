"""Samplers: which items a sample request gets (Reverb's sampler, one part of a table).

Both have the interface a :class:`~seasnake.services.replay.tables.Table` composes: ``kind``,
``request_type``, ``items(request)`` (what the rate limiter counts),
``sample(index, request, rng)`` (reply header and arrays, or ``SampleError``; ``index``: the
table's store's, :mod:`~seasnake.services.replay.stores`) and ``error_reply(error)``.

- :class:`UniformEpisodeSampler`: a trial uniformly among those matching the filter (and long
  enough), then a start uniformly among that trial's valid starts (the paper: "a random start in
  a random trial"); a named (trial, window, start) is the deterministic form. With no window,
  each draw yields the episodes of *all* windows at that (trial, start), window 0 first.
- :class:`UniformTransitionSampler`: transitions uniformly, with replacement, from the index.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from seasnake.common.codec import Message
from seasnake.common.messages.replay import (
    EpisodeBatch,
    EpisodeRequest,
    TransitionBatch,
    TransitionRequest,
)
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

    kind: ClassVar[str] = "episodes"
    request_type: ClassVar[type[Message]] = EpisodeRequest

    def __init__(self, max_bytes: int | None = None) -> None:
        self.max_bytes = max_bytes

    @staticmethod
    def items(request: EpisodeRequest) -> int:
        """Episodes a request asks for (an all-windows request: count * 6)."""
        return request.count * 6 if request.window is None else request.count

    def sample(
        self, trials: TrialIndex, request: EpisodeRequest, rng: np.random.Generator
    ) -> tuple[EpisodeBatch, dict[str, np.ndarray]]:
        """Choose and cut the episodes (the table holds its lock around this)."""
        keys = self.choose(trials, request, rng)
        chosen = {key.trial: trials.get(key.trial) for key in keys}
        sample = self.cut(chosen, keys, request)
        header = EpisodeBatch(
            trials=[key.trial for key in keys],
            windows=[key.window for key in keys],
            starts=[key.start for key in keys],
        )
        return header, sample.arrays(request.length)

    @staticmethod
    def error_reply(error: str) -> EpisodeBatch:
        return EpisodeBatch(error=error)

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

    def cut(
        self, trials: dict[str, Trial], keys: list[EpisodeKey], request: EpisodeRequest
    ) -> EpisodeSample:
        """Cut the chosen episodes with the project's one cutter
        (``seasnake.common.window_mdp``), with the request's reward and label definitions."""
        from seasnake.common.window_mdp import EpisodeError, cut_episode

        length = request.length
        reply_bytes = len(keys) * length * (7 + 1 + 1) * 8
        if self.max_bytes is not None and reply_bytes > self.max_bytes:
            raise SampleError(
                f"{len(keys)} episodes of {length} steps ({reply_bytes} bytes) exceed"
                f" {self.max_bytes} bytes: ask for fewer"
            )

        episodes = []
        for key in keys:
            try:
                episode = cut_episode(
                    trials[key.trial],
                    key.window,
                    key.start,
                    length,
                    reward=request.reward,
                    labels=request.labels,
                )
                episodes.append(episode)
            except EpisodeError as exc:
                raise SampleError(str(exc)) from None
        return EpisodeSample(keys, episodes)


class UniformTransitionSampler:
    """Uniform transitions with replacement from the table's index (optionally one actor kind)."""

    kind: ClassVar[str] = "transitions"
    request_type: ClassVar[type[Message]] = TransitionRequest

    def __init__(self, max_bytes: int | None = None) -> None:
        self.max_bytes = max_bytes
        self.sampled_batches = 0

    @staticmethod
    def items(request: TransitionRequest) -> int:
        return request.count

    def sample(
        self, index: TransitionIndex, request: TransitionRequest, rng: np.random.Generator
    ) -> tuple[TransitionBatch, dict[str, np.ndarray]]:
        arrays = index.sample(
            request.count, rng, None, request.actor_kind, max_bytes=self.max_bytes
        )
        header = self._header(request)
        self.sampled_batches += 1
        return header, arrays

    def _header(self, request: Any) -> TransitionBatch:
        return TransitionBatch(
            actor_id="replay",
            actor_kind=getattr(request, "actor_kind", None) or "",
            env_id=getattr(request, "env_id", None) or "",
            seq=self.sampled_batches,
        )

    def error_reply(self, error: str) -> TransitionBatch:
        return TransitionBatch(actor_id="replay", seq=0, error=error)

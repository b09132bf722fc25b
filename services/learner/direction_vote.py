"""Screening gradients by direction: each identity's persistent direction against the others'.

A norm screen (``screen.py``) cannot see a hostile actor that sends gradients of an honest size
pointing the wrong way: random noise (a third of the updates being noise slowed a CartPole
session x1.9, issue 25) or a fixed bias such as the gradient of ``-log pi(a=0)``. A single honest
gradient is too noisy to judge, so each identity is judged by its *direction*: an exponential
mean (:data:`BETA`, about 10 gradients) of its unit gradients, like the worker momentum of
Karimireddy et al., "Learning from History for Byzantine Robust Optimization" (ICML 2021).
Honest identities estimate the same expected gradient, so their directions agree; noise averages
towards zero and a bias unrelated to the task points elsewhere.

The verdict is a vote of the others: an identity's *agreement* is the ``ceil((n - 1) / 2)``-th
largest cosine between its direction and those of the other ``n - 1`` voters (identities with
at least :data:`MIN_DIRECTIONS` gradients, one heard from in the last :data:`VOTER_TIMEOUT_S`),
so it must agree with at least half of the others. An honest identity in an honest majority
does; a noise sender (cosine about 0 with everyone) or a bias, or a minority of colluders that
agree only with each other, do not. Below ``min_cosine`` its gradient is rejected as
``outlier_direction``; accepted or not, its gradients keep moving its own direction, so it is
let back in when it agrees again. With fewer than :data:`MIN_VOTERS` voters nothing is judged:
two identities are no majority.

A newcomer is judged from its first gradient (its direction is then that gradient's) but votes
only once it has sent :data:`MIN_DIRECTIONS`. Both matter at the start of a session, when
nobody votes yet: a noise sender that joined two CartPole actors as they started had 15 of its
gradients applied when it was judged from its 16th and everyone voted from their 16th, 9 when
it was judged from its first; those few early steps of noise were enough to slow the session to
its return (``bench/bench_insiders.py malicious --robust``, docs/security.md).

A coordinate-wise median of the directions was tried first: with three voters in a few
thousand dimensions a bias kept a cosine of 0.34-0.41 with it (the median takes the bias's
coordinate wherever it lies between the two honest ones), against 0.67-0.70 for the honest
identities.

What it cannot stop: an identity that sends the honest direction (it is then one honest vote),
a bias small enough to stay within the honest spread, or a majority of hostile identities.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from seasnake.services.learner.kind import Rejected

BETA = np.float32(0.9)  # an identity's direction averages its last ~10 unit gradients
MIN_DIRECTIONS = 4  # gradients before an identity votes (it is judged from its first)
MIN_VOTERS = 3  # an honest majority needs at least three
VOTER_TIMEOUT_S = 30.0  # an identity that stopped sending stops voting
MAX_IDENTITIES = 64  # directions kept (each one float32 per parameter); the oldest go first


class DirectionVote:
    """The identities' directions and each one's agreement with the others."""

    def __init__(self, num_params: int, min_cosine: float) -> None:
        self.num_params = num_params
        self.min_cosine = min_cosine
        self.directions: dict[str, np.ndarray] = {}
        self.lengths: dict[str, float] = {}  # each direction's norm, kept with it
        self.counts: dict[str, int] = {}
        self.heard: dict[str, float] = {}  # monotonic time of each identity's last gradient
        self.agreement: dict[str, float] = {}
        self.outliers: set[str] = set()  # identities whose last verdict was a rejection
        self.screened = 0

    def check(self, actor_id: str, grad: np.ndarray, norm: float) -> None:
        """Move ``actor_id``'s direction by ``grad`` (of ``norm``); raise :class:`Rejected` if
        it does not agree with at least half of the other voters."""
        if grad.shape != (self.num_params,) or not norm > 0 or not math.isfinite(norm):
            return  # zero gradients have no direction; wrong shapes are the kind's to reject
        direction = self._direction_of(actor_id)
        direction *= BETA
        direction += np.float32((1 - BETA) / norm) * grad
        length = self.lengths[actor_id] = float(np.linalg.norm(direction))
        self.counts[actor_id] += 1
        now = self.heard[actor_id] = time.monotonic()
        cosines = sorted(
            (
                _cosine(direction, length, other, self.lengths[peer])
                for peer, other in self.directions.items()
                if peer != actor_id and self._votes(peer, now)
            ),
            reverse=True,
        )
        if len(cosines) + 1 < MIN_VOTERS:
            self.agreement.pop(actor_id, None)
            return
        agreement = cosines[math.ceil(len(cosines) / 2) - 1]
        self.agreement[actor_id] = agreement
        if agreement >= self.min_cosine:
            self.outliers.discard(actor_id)
        else:
            self.outliers.add(actor_id)
            self.screened += 1
            raise Rejected(
                "outlier_direction",
                f"direction agrees with half of the other {len(cosines)} identities only to a "
                f"cosine of {agreement:.2f} (< {self.min_cosine:g})",
            )

    def _direction_of(self, actor_id: str) -> np.ndarray:
        direction = self.directions.get(actor_id)
        if direction is None:
            if len(self.directions) >= MAX_IDENTITIES:
                oldest = min(self.heard, key=self.heard.__getitem__)
                tables = (self.directions, self.lengths, self.counts, self.heard, self.agreement)
                for table in tables:
                    table.pop(oldest, None)
                self.outliers.discard(oldest)
            direction = self.directions[actor_id] = np.zeros(self.num_params, np.float32)
            self.counts[actor_id] = 0
        return direction

    def _votes(self, actor_id: str, now: float) -> bool:
        return (
            self.counts[actor_id] >= MIN_DIRECTIONS
            and now - self.heard[actor_id] <= VOTER_TIMEOUT_S
        )

    def status(self) -> dict[str, Any]:
        now = time.monotonic()
        return {
            "min_cosine": self.min_cosine,
            "voters": sum(self._votes(actor, now) for actor in self.directions),
            "outliers": self.screened,
            "agreement": {actor: round(value, 3) for actor, value in self.agreement.items()},
        }


def _cosine(a: np.ndarray, a_length: float, b: np.ndarray, b_length: float) -> float:
    lengths = a_length * b_length
    return float(np.dot(a, b)) / lengths if lengths > 0 else 0.0

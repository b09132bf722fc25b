"""When is a gradient too stale to apply? Measured in the sending actor's own updates.

A limit counted in learner versions cannot fit actors of different cadences: beside offline
workers that apply ~170 updates/s, a simulated snake that sends one gradient every ~2 s sees the
learner move ~340 versions during each rollout, so every one of its gradients would be "stale"
although it did nothing wrong. What makes a gradient useless is not how many *other* actors'
updates happened meanwhile, but an actor that keeps computing on old weights: a stuck weights
subscription, or a sender far ahead of what the learner has applied.

The policy (``docs/protocol.md``, "Staleness"): a gradient computed on version ``v`` is stale
only when BOTH

- more than ``max_staleness`` updates (of anyone) were applied since ``v`` (the version lag), and
- more than ``max_own_lag`` of *this actor's own* gradients were applied since ``v`` (its lag in
  its own update periods).

So an actor that takes the newest weights between its gradients (as
:class:`~seasnake.services.learner.client.LearnerClient` does) is never stale, whatever its
cadence: its own lag is at most its few gradients in flight. An actor stuck on old weights is
refused after ``max_own_lag`` more gradients. Accepted gradients are applied with full weight.

Per actor the learner keeps the versions at which its last ``max_own_lag + 1`` gradients were
applied, for at most ``max_actors`` actors (the least recently active is forgotten first). It is
not checkpointed: after a learner restart every actor starts with a clean record.
"""

from __future__ import annotations

from collections import OrderedDict, deque


class OwnUpdateLag:
    """Applied versions of each actor's recent gradients, to count its lag in its own updates."""

    def __init__(self, max_own_lag: int, max_actors: int = 10_000) -> None:
        if max_own_lag < 0:
            raise ValueError(f"max_own_lag must be >= 0, got {max_own_lag}")
        self.max_own_lag = max_own_lag
        self.max_actors = max_actors
        self._applied: OrderedDict[str, deque[int]] = OrderedDict()

    def __len__(self) -> int:
        return len(self._applied)

    def own_lag(self, actor_id: str, weights_version: int) -> int:
        """How many of ``actor_id``'s gradients were applied after ``weights_version`` (counted
        up to ``max_own_lag + 1``: beyond that the exact number does not matter)."""
        versions = self._applied.get(actor_id)
        if not versions:
            return 0
        return sum(1 for version in versions if version > weights_version)

    def applied(self, actor_id: str, version: int) -> None:
        """Record that one of ``actor_id``'s gradients made the learner's ``version``."""
        versions = self._applied.get(actor_id)
        if versions is None:
            versions = self._applied[actor_id] = deque(maxlen=self.max_own_lag + 1)
            if len(self._applied) > self.max_actors:
                self._applied.popitem(last=False)
        else:
            self._applied.move_to_end(actor_id)
        versions.append(version)

    def clear(self) -> None:
        self._applied.clear()

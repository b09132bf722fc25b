"""The roles of a distributed actor/learner system, after DeepMind Acme's ``core.py``.

One short file so a newcomer finds every role at a glance; the wire between them is in
``docs/protocol.md``. In seasnake the variable source is the learner's weights subscription
(``services/learner/client.py``, held by the actor's ``LearnerClient``: weights in, gradients
out), the adder is replay's (``services/actors/replay_adder.py``), so an actor talks to the
learner and to replay only through them; the loop an :class:`Actor` lives in is
``services/actors/loop.py``.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np


class Step(NamedTuple):
    """One environment step as the loop hands it to :meth:`Actor.observe` (a named tuple: one
    is made every step, and a tuple is made in a third of a frozen dataclass's time).

    ``episode_return`` is the finished episode's return on the step that ended it, else ``None``.
    """

    obs: Any
    action: Any
    reward: float
    next_obs: Any
    terminated: bool
    truncated: bool
    info: Mapping[str, Any] = MappingProxyType({})  # the env's info dict (read only)
    episode_return: float | None = None

    @property
    def ended(self) -> bool:
        return self.terminated or self.truncated


class Actor(abc.ABC):
    """Acts in an environment and learns (or lets a learner learn) from what it saw.

    Usage (what ``services/actors/loop.py`` does)::

        actor.observe_first(obs)
        while running:
            action = actor.select_action(obs)
            ... step the environment ...
            actor.observe(Step(obs, action, reward, next_obs, terminated, truncated))
            actor.update()
    """

    @abc.abstractmethod
    def select_action(self, observation: Any) -> Any:
        """The action to take in ``observation``."""

    def observe_first(self, observation: Any) -> None:  # noqa: B027 - optional hook
        """An episode starts at ``observation`` (default: nothing to remember)."""

    @abc.abstractmethod
    def observe(self, step: Step) -> None:
        """Record one step (to an adder, a rollout, ...)."""

    def update(self) -> None:  # noqa: B027 - optional hook
        """Take newer weights if it is time (default: the actor has none)."""


class VariableSource(abc.ABC):
    """Something that holds the newest policy weights.

    Usage::

        version, params = source.get_variables()
        model.load_flat_params(params)
    """

    @abc.abstractmethod
    def get_variables(self) -> tuple[int, np.ndarray] | None:
        """The newest ``(version, flat float32 parameters)``, or ``None`` if none arrived yet."""


class Adder(abc.ABC):
    """Writes experience somewhere (the replay server) without the actor caring how.

    Usage::

        adder.add(obs, action, reward, next_obs, terminated, truncated)
        ...
        adder.flush()
    """

    @abc.abstractmethod
    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray | int | float,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
    ) -> None:
        """Record one transition."""

    def flush(self) -> None:  # noqa: B027 - optional hook
        """Send whatever is buffered (default: nothing buffered)."""


class Learner(abc.ABC):
    """Turns gradients or data into new weights.

    Usage::

        while running:
            learner.step()
    """

    @abc.abstractmethod
    def step(self) -> None:
        """One update of the weights."""

    def run(self, num_steps: int | None = None) -> None:
        """Step forever, or ``num_steps`` times."""
        count = 0
        while num_steps is None or count < num_steps:
            self.step()
            count += 1


class Saveable(abc.ABC):
    """State that survives a restart: the learner's checkpoints, the replay's storage.

    Usage::

        saveable.save(directory)
        ...
        saveable.restore(directory)
    """

    @abc.abstractmethod
    def save(self, directory: Path) -> Path:
        """Write the state under ``directory``; return the file written."""

    @abc.abstractmethod
    def restore(self, directory: Path) -> bool:
        """Load the newest saved state; ``False`` when there is none."""

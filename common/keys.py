"""The Zenoh key space of one training namespace: ``seasnake/<namespace>/...``.

Every key any service publishes, subscribes or queries is built here, and documented in
``docs/protocol.md``. Keeping them in one place lets several trainings share a router and lets a
reader find the whole wire at a glance.

Keys an actor writes end in its identity (``learner/gradients/<actor_id>``, ...): the router's
access control lets each authenticated identity write only its own (``common/access_policy.py``)
and receivers check the payload's ``actor_id`` against that last chunk. The plain properties
(``learner_gradients``, ``replay_stream``, ...) are the wildcards the receivers subscribe to.
"""

from __future__ import annotations

from dataclasses import dataclass

ROOT = "seasnake"


@dataclass(frozen=True)
class Keys:
    """Key expressions of one namespace."""

    namespace: str = "default"

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.namespace}"

    # learner --------------------------------------------------------------------------------
    @property
    def learner_status(self) -> str:
        """Queryable (learner): JSON status."""
        return f"{self.prefix}/learner/status"

    @property
    def learner_gradients(self) -> str:
        """Subscriber (learner): gradient frames of every actor."""
        return f"{self.prefix}/learner/gradients/*"

    def learner_gradients_from(self, actor_id: str) -> str:
        """Put (actor ``actor_id``) -> the learner: its gradient frames."""
        return f"{self.prefix}/learner/gradients/{actor_id}"

    @property
    def learner_weights(self) -> str:
        """Put (learner) -> subscribers (actors): weight frames; also a queryable for the latest."""
        return f"{self.prefix}/learner/weights"

    # actors ---------------------------------------------------------------------------------
    def actor_alive(self, actor_id: str) -> str:
        """Liveliness token of one actor (declared by the actor, watched by the learner)."""
        return f"{self.prefix}/actors/alive/{actor_id}"

    @property
    def actors_alive_all(self) -> str:
        return f"{self.prefix}/actors/alive/*"

    # replay ---------------------------------------------------------------------------------
    @property
    def replay_status(self) -> str:
        """Queryable (replay): JSON status."""
        return f"{self.prefix}/replay/status"

    @property
    def replay_insert(self) -> str:
        """Queryable (replay): acknowledged transition inserts of every actor."""
        return f"{self.prefix}/replay/insert/*"

    def replay_insert_from(self, actor_id: str) -> str:
        """Get (actor ``actor_id``) -> replay: an acknowledged insert."""
        return f"{self.prefix}/replay/insert/{actor_id}"

    @property
    def replay_stream(self) -> str:
        """Subscriber (replay): fire-and-forget transition inserts of every actor."""
        return f"{self.prefix}/replay/stream/*"

    def replay_stream_from(self, actor_id: str) -> str:
        """Put (actor ``actor_id``) -> replay: fire-and-forget transition inserts."""
        return f"{self.prefix}/replay/stream/{actor_id}"

    @property
    def replay_trials(self) -> str:
        """Queryable (replay): acknowledged insert of whole trials of every uploader."""
        return f"{self.prefix}/replay/trials/*"

    def replay_trials_from(self, actor_id: str) -> str:
        """Get (recorder ``actor_id``, or an operator) -> replay: a trial upload."""
        return f"{self.prefix}/replay/trials/{actor_id}"

    @property
    def replay_ingest(self) -> str:
        """Queryable (replay): ingest trial files by path on the server's filesystem."""
        return f"{self.prefix}/replay/ingest"

    @property
    def replay_sample_episodes(self) -> str:
        """Queryable (replay): sample trial episodes."""
        return f"{self.prefix}/replay/sample/episodes"

    @property
    def replay_sample_transitions(self) -> str:
        """Queryable (replay): sample batches of online transitions."""
        return f"{self.prefix}/replay/sample/transitions"

    # body / windows (the paper's decentralized structure over the bus) ----------------------
    def body_step(self, body_id: str) -> str:
        """Put (body): the windows' states and the shared reward of one control step."""
        return f"{self.prefix}/body/{body_id}/step"

    def body_action(self, body_id: str, window: int | str) -> str:
        """Put (window worker): the increment chosen for one control step."""
        return f"{self.prefix}/body/{body_id}/action/{window}"

    def body_alive(self, body_id: str) -> str:
        return f"{self.prefix}/body/{body_id}/alive"

"""The Zenoh key space of one training namespace: ``seasnake/<namespace>/...``.

Every key any service publishes, subscribes or queries is built here, and documented in
``docs/protocol.md``. Keeping them in one place lets several trainings share a router and lets a
reader find the whole wire at a glance.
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
        """Put (actors) -> subscriber (learner): gradient frames."""
        return f"{self.prefix}/learner/gradients"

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
        """Queryable (replay): acknowledged transition inserts."""
        return f"{self.prefix}/replay/insert"

    @property
    def replay_stream(self) -> str:
        """Put (actors) -> subscriber (replay): fire-and-forget transition inserts."""
        return f"{self.prefix}/replay/stream"

    @property
    def replay_trials(self) -> str:
        """Queryable (replay): acknowledged insert of whole trials (recorder actors)."""
        return f"{self.prefix}/replay/trials"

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

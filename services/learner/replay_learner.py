"""Learner kind ``ddpg``: DDPG or TD3 on batches sampled from the replay server (Ape-X / Acme).

Actors only act and stream transitions (``seasnake actor env --explore``); this kind samples
uniform batches of the table of ``settings.env`` through the replay client, checks each batch
(:func:`~seasnake.services.learner.ddpg.check_batch`: shapes, finiteness, action bounds; a bad
one is counted by reason and never reaches the networks), takes one DDPG/TD3 update per batch
(:class:`~seasnake.services.learner.ddpg.DDPGAgent`) and gives the service the actor's flat
weights to publish on ``learner/weights`` as any kind does. How often it may sample is the
replay table's business: its samples-per-insert rate limiter (Reverb's ``SampleToInsertRatio``,
``SEASNAKE_REPLAY_TABLES``) answers ``rate_limited`` until actors have inserted enough, and this
kind then idles for the service's tick.

Select it with ``seasnake learner --kind ddpg --env ENV`` (``SEASNAKE_LEARNER_KIND=ddpg``); its
knobs are ``LearnerSettings.ddpg`` (:class:`~seasnake.services.learner.ddpg.DDPGSettings`,
``--ddpg '{"algorithm": "td3"}'`` or ``SEASNAKE_LEARNER_DDPG__ALGORITHM=td3``) and
``replay_batches`` (batches per sample request). A checkpoint holds the actor (as the published
network, so ``load_policy`` returns it), the critics, both targets and both optimizers.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import zenoh

from seasnake.common.codec import FrameError
from seasnake.common.keys import Keys
from seasnake.common.rate_meter import RateMeter
from seasnake.services.learner.ddpg import BadBatch, DDPGAgent, check_batch
from seasnake.services.learner.kind import LearnerKind, LearnerState, ModelMismatchError
from seasnake.services.replay.client import RATE_LIMITED, ReplayClient, ReplayUnavailable

if TYPE_CHECKING:
    from seasnake.services.learner.settings import LearnerSettings

log = logging.getLogger("seasnake.learner.ddpg")

#: How long one sample request may take before the kind gives the loop back (the replay server
#: itself holds a rate-limited request for up to its ``sample_timeout_s``).
SAMPLE_TIMEOUT_S = 2.0


class ReplayDDPGLearner(LearnerKind):
    """DDPG/TD3 from the replay server's table of ``settings.env``."""

    name = "ddpg"
    takes_gradients = False

    def __init__(self, settings: LearnerSettings) -> None:
        if settings.env is None:
            raise ValueError("the ddpg learner needs --env (the table it samples, and its spaces)")
        from seasnake.services.learner.settings import env_spaces

        observation_space, action_space = env_spaces(settings.env)
        from seasnake.common.deterministic_actor import deterministic_spec

        spec = deterministic_spec(observation_space, action_space, settings.ddpg.actor_hidden)
        torch.set_num_threads(1)
        self.settings = settings
        self.env_id = settings.env
        self.agent = DDPGAgent(
            spec.obs_dim,
            np.asarray(spec.action_low, np.float32),
            np.asarray(spec.action_high, np.float32),
            settings.ddpg,
            seed=settings.seed,
        )
        self.spec = self.agent.spec
        self.version = 0
        self.num_params = self.agent.actor.num_params()
        self.replay: ReplayClient | None = None
        self.rejected: Counter[str] = Counter()
        self.rate_limited = 0
        self.sample_errors: Counter[str] = Counter()
        self.last_sample_error = ""
        self.replay_unavailable = 0
        self.sampled = 0  # transitions received from replay
        self.samples = RateMeter()
        self.updates = RateMeter()
        self.table: dict[str, Any] = {}
        self._table_checked = 0.0

    # bus ---------------------------------------------------------------------------------------
    def connect(self, session: zenoh.Session, keys: Keys) -> None:
        self.replay = ReplayClient(session, keys, timeout=SAMPLE_TIMEOUT_S)

    def disconnect(self) -> None:
        if self.replay is not None:
            self.replay.close()
            self.replay = None

    # learning ----------------------------------------------------------------------------------
    def update(self, stop: threading.Event) -> int:
        """Sample ``replay_batches`` batches in one request and update on each good one."""
        if self.replay is None:
            stop.wait(0.25)
            return 0
        self._refresh_table()
        per_batch = self.settings.ddpg.batch_size
        count = per_batch * self.settings.replay_batches
        try:
            header, arrays = self.replay.sample_transitions(count=count, env_id=self.env_id)
        except ReplayUnavailable:
            self.replay_unavailable += 1
            stop.wait(0.25)
            return 0
        except FrameError as exc:
            self.rejected[exc.reason] += 1
            return 0
        if header.error:
            if header.error.startswith(RATE_LIMITED):
                self.rate_limited += 1
            else:  # e.g. no table yet: the sample failed, no batch came
                self.sample_errors[header.error.split(":", 1)[0]] += 1
                self.last_sample_error = header.error
                log.warning("replay could not sample %s: %s", self.env_id, header.error)
                stop.wait(0.25)
            return 0
        return self.learn_from(arrays)

    def learn_from(self, arrays: Mapping[str, np.ndarray]) -> int:
        """Check ``arrays`` (one or more batches back to back) and update on each good batch;
        a bad batch is counted by reason (``wrong_shape``, ``not_finite``...) and skipped."""
        agent = self.agent
        try:
            batch = check_batch(dict(arrays), agent.obs_dim, agent.low, agent.high)
        except BadBatch as exc:
            self.rejected[exc.reason] += 1
            log.warning("rejected a sampled batch: %s", exc)
            return 0
        total = len(batch)
        self.sampled += total
        self.samples.add(total)
        per_batch = self.settings.ddpg.batch_size
        done = 0
        for start in range(0, total - per_batch + 1, per_batch):
            losses = agent.update(batch[start : start + per_batch])
            if not np.isfinite(losses["critic"]):  # counted; the check above keeps data finite
                self.rejected["non_finite_loss"] += 1
            done += 1
        self.version += done
        self.updates.add(done)
        return done

    def weights(self) -> np.ndarray:
        return self.agent.actor.flat_params()

    # persistence -------------------------------------------------------------------------------
    def state(self) -> LearnerState:
        return LearnerState(
            model=self.agent.actor,  # type: ignore[arg-type]  # the published network
            optimizer_state={"ddpg": self.agent.state_dict()},
            counters={
                "ddpg_sampled": self.sampled,
                "ddpg_rejected": dict(self.rejected),
                "ddpg_rate_limited": self.rate_limited,
                # env steps behind this checkpoint (the table's inserts at the last refresh)
                "ddpg_table_inserted": int(self.table.get("inserted") or 0),
            },
        )

    def restore(self, payload: Mapping[str, Any]) -> None:
        if payload.get("model_spec", {}).get("policy") != "deterministic":
            raise ModelMismatchError("not a ddpg checkpoint (its network is not deterministic)")
        try:
            self.agent.load_state_dict(payload["optimizer_state"]["ddpg"])
        except ValueError as exc:
            raise ModelMismatchError(str(exc)) from None
        self.version = int(payload["version"])
        counters = payload.get("counters", {})
        self.sampled = int(counters.get("ddpg_sampled", 0))
        self.rejected = Counter(
            {str(k): int(v) for k, v in counters.get("ddpg_rejected", {}).items()}
        )
        self.rate_limited = int(counters.get("ddpg_rate_limited", 0))

    # status ------------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """Sampling rate, the samples/inserts ratio of the table, losses, rejections (the
        table's insert count as of the last refresh: status never waits on replay)."""
        inserted = self.table.get("inserted")
        losses = self.agent.last_losses
        updates, actor_updates = self.agent.counts  # one consistent pair
        return {
            "algorithm": self.settings.ddpg.algorithm,
            "env": self.env_id,
            "updates": updates,
            "actor_updates": actor_updates,
            "updates_per_s": round(self.updates.rate(), 2),
            "samples_per_s": round(self.samples.rate(), 1),
            "sampled": self.sampled,
            "inserted": inserted,
            "samples_per_insert": round(self.sampled / inserted, 3) if inserted else None,
            "rate_limited": self.rate_limited,
            "replay_unavailable": self.replay_unavailable,
            "sample_errors": dict(self.sample_errors),
            "last_sample_error": self.last_sample_error,
            "rejected": dict(self.rejected),
            "rejected_total": sum(self.rejected.values()),
            "losses": {k: (float(v) if np.isfinite(v) else None) for k, v in losses.items()},
        }

    def _refresh_table(self) -> None:
        """Read the table's counters from the replay status (learner thread, every 2 s)."""
        now = time.monotonic()
        if self.replay is None or now - self._table_checked < 2.0:
            return
        self._table_checked = now
        try:
            doc = self.replay.status()
        except (ReplayUnavailable, zenoh.ZError, ValueError):  # best effort: stale numbers
            return
        self.table = find_table(doc or {}, self.env_id)


def find_table(doc: Mapping[str, Any], name: str) -> dict[str, Any]:
    """The transition table ``name``'s entry in a replay status document (``{}`` if absent)."""
    tables = doc.get("tables")
    entry = tables.get(name) if isinstance(tables, Mapping) else None
    return dict(entry) if isinstance(entry, Mapping) else {}

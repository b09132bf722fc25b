"""Replay tables, in the manner of Reverb's ``Table(sampler, remover, max_size, rate_limiter,
signature)``: the server routes requests to tables, and tables do the work.

One :class:`Table` type, whatever its items, composed from

- a *store* (:mod:`~seasnake.services.replay.stores`, one interface for transitions and for
  trials): the items, bounded in items (transitions; for the episode table, trial steps) AND in
  bytes, beyond either the oldest leaving the sampling index first (Reverb's FIFO remover; files
  stay), and their *signature* (:mod:`~seasnake.services.replay.signature`): dtype, shape and
  finite bounds of every field, checked on every insert (rejections counted by reason, per
  table);
- a *sampler* (:mod:`~seasnake.services.replay.samplers`): uniform transitions, or uniform
  episodes (a random start in a random trial);
- a *rate limiter* (:mod:`~seasnake.services.replay.rate_limiter`): ``MinSize`` or
  ``SampleToInsertRatio``, validated at construction.

A replay server holds one episode table (``episodes``: the trials) and one transition table per
environment id (inserts and sample requests name it by ``env_id``): declared in the settings
(``SEASNAKE_REPLAY_TABLES``), or made on an environment's first insert with the default limits,
its signature read from the environment's spaces when gymnasium can build it. Usage in-process::

    table = Table.from_spaces("Pendulum-v1", env.observation_space, env.action_space,
                              max_size=100_000, max_bytes=64 << 20,
                              rate_limiter=SampleToInsertRatio(8.0, min_size_to_sample=1000))
    table.check(block)          # FrameError("out_of_bounds", ...) for a bad insert
    table.insert([block])
    if table.rate_limiter.acquire(256, timeout=1.0):
        header, arrays = table.sample(TransitionRequest(count=256), rng)
"""

from __future__ import annotations

import logging
import threading
from collections import Counter
from collections.abc import Callable
from typing import Any, Generic, Literal, TypeVar

import numpy as np
from pydantic import BaseModel, Field

from seasnake.common.codec import FrameError, Message
from seasnake.common.messages.replay import EpisodeRequest, TransitionRequest
from seasnake.common.rate_meter import RateMeter
from seasnake.services.replay.index import SampleError
from seasnake.services.replay.metrics import Rejections
from seasnake.services.replay.rate_limiter import RateLimiter, make_rate_limiter
from seasnake.services.replay.records import TransitionBlock
from seasnake.services.replay.samplers import UniformEpisodeSampler, UniformTransitionSampler
from seasnake.services.replay.signature import Signature
from seasnake.services.replay.stores import ItemStore, TransitionStore, TrialStore

log = logging.getLogger("seasnake.replay")

EPISODES = "episodes"

Sampler = UniformEpisodeSampler | UniformTransitionSampler
Store = TypeVar("Store", bound=ItemStore)


class Table(Generic[Store]):
    """One table: a store bounded in items and bytes, its sampler, a rate limiter."""

    def __init__(
        self, name: str, sampler: Sampler, store: Store, *, rate_limiter: RateLimiter
    ) -> None:
        if store.max_size < 1:
            raise ValueError(f"table {name!r}: max_size ({store.max_size}) must be at least 1")
        if store.max_bytes < store.item_bytes:
            raise ValueError(
                f"table {name!r}: max_bytes ({store.max_bytes}) is less than one item"
                f" ({store.item_bytes} B)"
            )
        if store.max_items is not None and rate_limiter.min_size > store.max_items:
            raise ValueError(
                f"table {name!r}: min_size_to_sample ({rate_limiter.min_size}) exceeds the"
                f" capacity ({store.max_items} items): it could never be sampled"
            )
        self.name = name
        self.sampler = sampler
        self.store = store
        self.rate_limiter = rate_limiter
        self.rejected = Rejections()
        self.insert_meter = RateMeter()
        self.sample_meter = RateMeter()
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ constructors
    @classmethod
    def transitions(
        cls,
        name: str,
        signature: Signature,
        *,
        max_size: int,
        max_bytes: int,
        rate_limiter: RateLimiter,
        max_sample_bytes: int | None = None,
    ) -> Table[TransitionStore]:
        """A table of uniformly sampled transitions with ``signature``."""
        return Table(
            name,
            UniformTransitionSampler(max_sample_bytes),
            TransitionStore(signature, max_size, max_bytes),
            rate_limiter=rate_limiter,
        )

    @classmethod
    def from_spaces(
        cls, name: str, observation_space: Any, action_space: Any, **limits: Any
    ) -> Table[TransitionStore]:
        """A transition table for any gymnasium observation and action space (bounds
        included); ``limits``: ``max_size``, ``max_bytes``, ``rate_limiter``,
        ``max_sample_bytes``."""
        return cls.transitions(
            name, Signature.from_spaces(observation_space, action_space), **limits
        )

    @classmethod
    def episodes(
        cls,
        *,
        max_size: int,
        max_bytes: int,
        rate_limiter: RateLimiter,
        max_sample_bytes: int | None = None,
        name: str = EPISODES,
    ) -> Table[TrialStore]:
        """The trial table: ``max_size`` in trial steps; episodes cut uniformly from it."""
        return Table(
            name,
            UniformEpisodeSampler(max_sample_bytes),
            TrialStore(max_size, max_bytes),
            rate_limiter=rate_limiter,
        )

    # ------------------------------------------------------------------ properties
    @property
    def kind(self) -> str:
        return self.sampler.kind

    @property
    def signature(self) -> Signature:
        return self.store.signature

    @property
    def capacity(self) -> int:
        """What the store keeps (transitions: ``min(max_size, max_bytes // item bytes)``)."""
        return self.store.capacity

    @property
    def size(self) -> int:
        """Items held now (transitions, or trials for the episode table)."""
        return self.store.size

    # ------------------------------------------------------------------ inserts
    def check(self, item: Any) -> None:
        """Raise ``FrameError`` (reason counted in this table) unless ``item`` matches the
        signature."""
        try:
            self.store.check(item)
        except FrameError as exc:
            self.rejected.add(exc.reason)
            raise

    def insert(self, items: list[Any]) -> int:
        """Hold checked items (transition blocks, or ``(trial, digest)`` pairs); return the
        items added. The oldest leave beyond the capacity."""
        with self._lock:
            count = 0
            for item in items:
                count += self.store.add(item)
            size = self.store.size
        self.insert_meter.add(count)
        self.rate_limiter.inserted_items(count, size)
        return count

    # ------------------------------------------------------------------ sampling
    def items(self, request: Message) -> int:
        """What ``request`` counts against the rate limiter."""
        return self.sampler.items(request)  # type: ignore[arg-type]

    def sample(
        self, request: EpisodeRequest | TransitionRequest, rng: np.random.Generator
    ) -> tuple[Message, dict[str, np.ndarray]]:
        """The reply to an admitted request: (header, arrays), or a header with ``error`` set
        and no arrays (reason ``bad_sample`` counted)."""
        try:
            with self._lock:
                header, arrays = self.sampler.sample(self.store.index, request, rng)  # type: ignore[arg-type]
        except SampleError as exc:
            self.rejected.add("bad_sample")
            return self.error_reply(f"bad_sample: {exc}"), {}
        self.sample_meter.add(len(next(iter(arrays.values()))))  # transitions, or episodes
        return header, arrays

    def error_reply(self, error: str) -> Message:
        return self.sampler.error_reply(error)

    # ------------------------------------------------------------------ status
    def status(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "sampler": type(self.sampler).__name__,
            "size": self.size,
            "max_size": self.store.max_size,
            "max_bytes": self.store.max_bytes,
            "capacity": self.capacity,
            "evicted": self.store.evicted,
            "inserted": self.insert_meter.total,
            "sampled": self.sample_meter.total,
            "inserts_per_s": round(self.insert_meter.rate(), 3),
            "samples_per_s": round(self.sample_meter.rate(), 3),
            "rate_limiter": self.rate_limiter.describe(),
            "signature": self.signature.describe(),
            "rejected": self.rejected.snapshot(),
            **self.store.status(),
        }


class TableConfig(BaseModel):
    """A transition table declared ahead (``SEASNAKE_REPLAY_TABLES``, a JSON list of these)."""

    name: str = Field(max_length=128, description="the env id its inserts name")
    max_size: int = Field(default=1_000_000, ge=1, description="transitions kept")
    max_bytes: int = Field(default=256 * 1024 * 1024, ge=1, description="bytes kept")
    min_size_to_sample: int = Field(default=1, ge=1)
    samples_per_insert: float | None = Field(default=None, gt=0)
    error_buffer: float = Field(default=1024.0, ge=0)
    signature: Literal["env", "first_batch"] = Field(
        default="env", description="from the env's spaces (gymnasium.make), or the first batch"
    )

    def rate_limiter(self) -> RateLimiter:
        return make_rate_limiter(
            self.min_size_to_sample, self.samples_per_insert, self.error_buffer
        )


class Tables:
    """The tables of one server: the episode table, and transition tables by env id.

    ``declared`` tables are built at construction (a bad one raises ``ValueError``); an
    undeclared env id gets a table on its first insert, from ``defaults`` (signature from the
    env's spaces when ``signature_from_env`` and gymnasium builds it, else the first batch's),
    at most ``max_tables`` of them. ``on_new`` is called with each new table."""

    def __init__(
        self,
        episodes: Table[TrialStore],
        defaults: TableConfig,
        declared: list[TableConfig] | None = None,
        *,
        max_tables: int = 16,
        signature_from_env: bool = True,
        max_sample_bytes: int | None = None,
        on_new: Callable[[Table], None] | None = None,
        tables_per_identity: int = 0,
        env_ids: list[str] | None = None,
    ) -> None:
        self.episodes = episodes
        self.tables_per_identity = tables_per_identity
        self.env_ids = set(env_ids or ())
        self.created_by: Counter[str] = Counter()
        self.defaults = defaults
        self.max_tables = max_tables
        self.signature_from_env = signature_from_env
        self.max_sample_bytes = max_sample_bytes
        self.on_new = on_new
        self._lock = threading.Lock()
        self._transitions: dict[str, Table[TransitionStore]] = {}
        declared = list(declared or [])
        self._declared = {config.name: config for config in declared}
        for config in declared:
            if config.signature == "env":
                self._add(self._build(config, Signature.from_env(config.name)))

    def _build(self, config: TableConfig, signature: Signature) -> Table[TransitionStore]:
        return Table.transitions(
            config.name,
            signature,
            max_size=config.max_size,
            max_bytes=config.max_bytes,
            rate_limiter=config.rate_limiter(),
            max_sample_bytes=self.max_sample_bytes,
        )

    def _add(self, table: Table[TransitionStore]) -> Table[TransitionStore]:
        self._transitions[table.name] = table  # a transition table's name is its env id
        if self.on_new is not None:
            self.on_new(table)
        return table

    def all(self) -> list[Table]:
        with self._lock:
            return [self.episodes, *self._transitions.values()]

    def transition_tables(self) -> list[Table[TransitionStore]]:
        with self._lock:
            return list(self._transitions.values())

    def for_insert(
        self, block: TransitionBlock, creator: str | None = None
    ) -> Table[TransitionStore]:
        """The table of ``block.env_id``, made now if it is new; ``FrameError`` when no more
        tables may be made (in all, by ``creator``, or for this env id)."""
        with self._lock:
            table = self._transitions.get(block.env_id)
            if table is not None:
                return table
            if creator is not None:
                self._may_create(block.env_id, creator)
            if len(self._transitions) >= self.max_tables:
                raise FrameError(
                    "too_many_tables",
                    f"no table for env {block.env_id!r} and {self.max_tables} exist already",
                )
            config = self._declared.get(block.env_id) or self.defaults.model_copy(
                update={"name": block.env_id}
            )
            table = self._add(self._build(config, self._signature(config, block)))
            if creator is not None:
                self.created_by[creator] += 1
            return table

    def _may_create(self, env_id: str, creator: str) -> None:
        if self.env_ids and env_id not in self.env_ids and env_id not in self._declared:
            raise FrameError(
                "unknown_env", f"env {env_id!r} is not one of the session's {sorted(self.env_ids)}"
            )
        if self.tables_per_identity and self.created_by[creator] >= self.tables_per_identity:
            raise FrameError(
                "over_quota",
                f"{creator} created {self.created_by[creator]} tables already "
                f"(tables_per_identity {self.tables_per_identity}); no table for {env_id!r}",
            )

    def _signature(self, config: TableConfig, block: TransitionBlock) -> Signature:
        if config.signature == "env" and self.signature_from_env and block.env_id:
            import gymnasium  # the seasnake/* ids are registered by importing seasnake

            if block.env_id in gymnasium.registry:
                try:
                    return Signature.from_env(block.env_id)
                except ValueError as exc:
                    log.warning("table %r: %s; its first batch defines it", block.env_id, exc)
        return Signature.from_arrays(block.arrays)

    def for_sample(self, request: TransitionRequest) -> Table[TransitionStore]:
        """The transition table a sample request names: ``NoTableYet`` when it names one no
        insert has made yet (or none holds data), ``SampleError`` when the choice is
        ambiguous."""
        needs = self.defaults.min_size_to_sample
        with self._lock:
            if request.env_id is not None:
                table = self._transitions.get(request.env_id)
                if table is None:
                    config = self._declared.get(request.env_id)
                    needs = config.min_size_to_sample if config else needs
                    raise NoTableYet(
                        f"rate_limited: table {request.env_id!r} holds 0 items (no insert"
                        f" yet), sampling needs {needs}"
                    )
                return table
            tables = [table for table in self._transitions.values() if table.size]
        if len(tables) == 1:
            return tables[0]
        if not tables:
            raise NoTableYet(
                f"rate_limited: no table holds transitions yet, sampling needs {needs}"
            )
        names = sorted(table.name for table in tables)
        raise SampleError(f"several tables hold transitions {names}: filter by env_id")


class NoTableYet(SampleError):
    """A sample request for transitions no insert has brought yet (a rate-limited reply: the
    client retries, as after any ``rate_limited``)."""

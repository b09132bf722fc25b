"""Replay server settings, read from the environment (``SEASNAKE_REPLAY_*``) or CLI flags.

One flat model (a :class:`~seasnake.common.settings.ProcessSettings`): every knob of the storage
(segment size, fsync policy), the tables (capacities, signatures) and the Reverb-style rate
limiting is a documented field here; the CLI options are derived from these fields.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from seasnake.common.settings import ProcessSettings
from seasnake.services.replay.tables import TableConfig


class ReplaySettings(ProcessSettings):
    """Configuration of one replay server."""

    model_config = SettingsConfigDict(env_prefix="SEASNAKE_REPLAY_")

    data_dir: Path = Field(default=Path("runs/replay"), description="Data directory")
    segment_bytes: int = Field(
        default=64 * 1024 * 1024, ge=4096, description="Rotate transition segments past this size"
    )
    capacity: int = Field(
        default=1_000_000, ge=1, description="Online transitions kept per table (max_size)"
    )
    table_bytes: int = Field(
        default=256 * 1024 * 1024, ge=1024, description="Bytes kept per transition table"
    )
    trial_steps: int = Field(
        default=50_000_000, ge=1, description="Trial steps kept in the episode table"
    )
    trial_bytes: int = Field(
        default=8 * 1024**3, ge=1024, description="Bytes of trials kept in the episode table"
    )
    max_tables: int = Field(default=16, ge=1, description="Most transition tables (one per env id)")
    tables_per_identity: int = Field(
        default=2,
        ge=0,
        description="Most transition tables one identity's inserts may create (0 = no bound)",
    )
    env_ids: list[str] = Field(
        default_factory=list,
        description="Env ids inserts may create tables for (declared tables too); empty: any",
    )
    identity_bytes: int = Field(
        default=512 * 1024 * 1024,
        ge=0,
        description="Most transition bytes one identity may store (memory and disk, recovered "
        "data included); past it its inserts are over_quota (0 = no bound)",
    )
    max_value_abs: float = Field(
        default=1e6,
        gt=0,
        description="Floats of an insert (obs, action, reward; unbounded dimensions too) beyond "
        "this magnitude are out_of_bounds",
    )
    signature_from_env: bool = Field(
        default=True,
        description="A new env id's table signature from its gymnasium spaces (bounds "
        "included) when gymnasium can build it; else from its first batch",
    )
    tables: list[TableConfig] = Field(
        default_factory=list,
        description="Transition tables declared ahead (JSON list of TableConfig)",
    )
    group_commit_max: int = Field(
        default=64, ge=1, description="most inserts written under one flush + fsync"
    )
    stream_fsync_s: float = Field(
        default=1.0, gt=0, description="fsync interval when only fire-and-forget data arrives"
    )
    max_frame_bytes: int = Field(
        default=16 * 1024 * 1024, ge=1024, description="larger frames are rejected (too_large)"
    )
    max_sample_bytes: int = Field(
        default=32 * 1024 * 1024, ge=1024, description="larger sample replies are refused"
    )
    max_batch: int = Field(default=65_536, ge=1, description="most transitions in one batch")
    max_obs_elements: int = Field(
        default=4096, ge=1, description="most numbers in one observation or action"
    )
    min_transitions: int = Field(
        default=1, ge=1, description="online transitions needed before sampling them"
    )
    min_trials: int = Field(default=1, ge=1, description="trials needed before sampling episodes")
    samples_per_insert: float | None = Field(
        default=None,
        gt=0,
        description="sampled / inserted transitions limit (None: unlimited), Reverb's SPI",
    )
    spi_error_buffer: float = Field(
        default=1024.0,
        ge=1,
        description="slack of the samples-per-insert limit, in samples (>= max(1, spi))",
    )
    queue_max_bytes: int = Field(
        default=256 * 1024 * 1024,
        ge=1024,
        description="bytes of received frames waiting for the writer (and for the ingest "
        "thread), each; past it a frame is refused as overloaded",
    )
    import_root: Path | None = Field(
        default=None,
        description="replay/ingest requests read trial files only below this folder; unset: "
        "ingest by path over the bus is off (the --ingest paths given at start still load)",
    )
    connect_timeout_s: float = Field(
        default=30.0, ge=0, description="keep retrying the router this long at start"
    )
    metrics_port: int | None = Field(
        default=None,
        ge=0,
        le=65535,
        description="serve the status numbers as Prometheus text at http://METRICS_HOST:PORT/"
        "metrics (0: any free port; default: off)",
    )
    metrics_host: str = Field(
        default="127.0.0.1", description="address of the metrics endpoint (0.0.0.0 in a container)"
    )
    sample_timeout_s: float = Field(
        default=1.0, ge=0, description="a rate-limited sample waits this long, then errors"
    )

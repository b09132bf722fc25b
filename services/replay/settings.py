"""Replay server settings, read from the environment (``SEASNAKE_REPLAY_*``) or CLI flags.

One flat model, like the learner's: every knob of the storage (segment size, fsync policy), the
sampling index (capacity) and the Reverb-style rate limiting is a documented field here.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class ReplaySettings(BaseSettings):
    """Configuration of one replay server."""

    model_config = SettingsConfigDict(env_prefix="SEASNAKE_REPLAY_", extra="ignore")

    data_dir: Path = Field(default=Path("runs/replay"), description="where segments live")
    segment_bytes: int = Field(
        default=64 * 1024 * 1024, ge=4096, description="rotate a transition segment past this"
    )
    capacity: int = Field(
        default=1_000_000, ge=1, description="online transitions kept in the sampling index"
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
        default=1024.0, ge=0, description="slack of the samples-per-insert limit, in samples"
    )
    sample_timeout_s: float = Field(
        default=1.0, ge=0, description="a rate-limited sample waits this long, then errors"
    )

"""Presets: named adjustments of the compose file for one kind of local session.

A preset (``deploy/presets/NAME.yaml``, or any YAML file given by path) picks which services run,
overrides their replicas, environment or command, and sets the session's default duration and
its closing evaluation. ``full`` runs the compose file unchanged.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, Field, ValidationError

from seasnake.services.launcher.sim_database import SimDatabaseSpec


class ServiceOverride(BaseModel):
    replicas: int | None = Field(default=None, ge=0)
    command: list[str] | None = None
    args: list[str] = Field(
        default_factory=list,
        description="options that replace the command's own of the same name (others appended)",
    )
    environment: dict[str, str] = Field(default_factory=dict, description="merged over compose's")


class EvaluationSpec(BaseModel):
    """How the session's final checkpoint is judged at the end."""

    kind: Literal["gym", "snake", "none"] = "none"
    env: str = "CartPole-v1"
    episodes: int = Field(default=5, ge=1, description="gym: greedy episodes")
    trials: int = Field(default=2, ge=1, description="snake: trials per controller")
    seconds: float = Field(default=5.0, gt=0, description="snake: length of each trial")
    seed: int = Field(default=0, description="snake: evaluation seed (common/evaluation.py)")
    workers: int = Field(default=2, ge=1, description="snake: simulation processes")


class Preset(BaseModel):
    name: str = "full"
    description: str = ""
    duration: float | None = Field(default=None, gt=0, description="seconds; None: until Ctrl-C")
    services: list[str] | None = Field(default=None, description="services to run (all: None)")
    overrides: dict[str, ServiceOverride] = Field(default_factory=dict)
    evaluation: EvaluationSpec = Field(default_factory=EvaluationSpec)
    sim_database: SimDatabaseSpec | None = Field(
        default=None,
        description="simulated compliant trials generated once (cached) and ingested by replay",
    )


class PresetError(ValueError):
    """A preset that is missing or malformed."""


def preset_dir(compose_file: Path) -> Path:
    return compose_file.resolve().parent / "presets"


def available_presets(compose_file: Path) -> list[str]:
    folder = preset_dir(compose_file)
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


def load_preset(name_or_path: str, compose_file: Path) -> Preset:
    """A preset by name (``deploy/presets/NAME.yaml`` next to the compose file) or by path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = preset_dir(compose_file) / f"{name_or_path}.yaml"
    if not path.is_file():
        if name_or_path == "full":
            return Preset()
        known = ", ".join(available_presets(compose_file)) or "none"
        raise PresetError(f"no preset {name_or_path!r} (looked for {path}; known: {known})")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
        return Preset.model_validate({"name": path.stem, **raw})
    except (OSError, yaml.YAMLError, ValidationError) as exc:
        raise PresetError(f"preset {path} is invalid: {exc}") from None

"""Every constant of the shape-space controller, as one validated, immutable parameter model.

The values are those of the SEA snake as its hardware logs show them (see
``shape-control.md``'s constants table). Trials vary the admittance gains, the desired shape
force and the body size, so each is a field here rather than a literal in the controller.

The four admittance vectors ``M``, ``B``, ``K`` and ``tauD`` each hold ``2 * n_windows`` values:
the amplitude block (one per window) then the spatial-frequency block. When one is not given,
its default is built for the model's ``n_windows`` (e.g. ``M = (1.5,) * W + (2.0,) * W``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

#: Per-block defaults (amplitude, frequency) of the diagonal gains and desired force.
_BLOCK_DEFAULTS: dict[str, tuple[float, float]] = {
    "M": (1.5, 2.0),
    "B": (3.0, 1.0),
    "K": (4.0, 1.0),
    "tauD": (3.0, 0.0),
}


def _blocks(amplitude: float, frequency: float, n_windows: int) -> tuple[float, ...]:
    return (float(amplitude),) * n_windows + (float(frequency),) * n_windows


class ShapeParams(BaseModel):
    """The controller's constants; frozen so that one object can be shared by many robots."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    n_modules: int = Field(default=16, ge=2, le=256, description="modules (1 = head)")
    n_windows: int = Field(default=6, ge=1, le=64, description="shape windows (agents)")
    steepness: float = Field(default=200.0, gt=0, description="slope m of window sigmoids")
    ws0: float = Field(default=3 * math.pi, gt=0, description="nominal spatial frequency")
    wT: float = Field(default=1.8, gt=0, description="temporal frequency, rad/s")
    A0: float = Field(default=math.pi / 4, ge=0, description="nominal amplitude")
    dt: float = Field(default=math.pi / 160, gt=0, description="control period, s")
    shift_threshold: float = Field(
        default=-0.333333333,
        description="window shift when l_0 exceeds this (the robot's literal, not -1/3)",
    )
    M: tuple[float, ...] = Field(description="admittance mass diagonal (2W)")
    B: tuple[float, ...] = Field(description="admittance damping diagonal (2W)")
    K: tuple[float, ...] = Field(description="admittance stiffness diagonal (2W)")
    tauD: tuple[float, ...] = Field(description="constant desired shape force (2W)")

    @model_validator(mode="before")
    @classmethod
    def _fill_block_defaults(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        data = dict(data)
        n_windows = int(data.get("n_windows", 6))
        for name, (amplitude, frequency) in _BLOCK_DEFAULTS.items():
            if data.get(name) is None:
                data[name] = _blocks(amplitude, frequency, n_windows)
        return data

    @model_validator(mode="after")
    def _check_lengths(self) -> ShapeParams:
        width = 2 * self.n_windows
        for name in _BLOCK_DEFAULTS:
            values = getattr(self, name)
            if len(values) != width:
                raise ValueError(f"{name} needs {width} values (2 * n_windows), got {len(values)}")
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"{name} must be finite")
        if any(v <= 0 for v in self.M):
            raise ValueError("M must be positive (it is inverted)")
        return self

    @property
    def shape_size(self) -> int:
        """Length of the desired-shape vector x: amplitudes then frequencies (2W)."""
        return 2 * self.n_windows

    @property
    def gait_period(self) -> float:
        """Ts = 2 pi / wT, the duration of one gait cycle in seconds."""
        return 2 * math.pi / self.wT

    def nominal_shape(self) -> np.ndarray:
        """x_nom = (A0 x W, ws0 x W)."""
        return np.array(_blocks(self.A0, self.ws0, self.n_windows))

    def with_diagonals(
        self,
        *,
        M: tuple[float, ...] | list[float] | None = None,
        B: tuple[float, ...] | list[float] | None = None,
        K: tuple[float, ...] | list[float] | None = None,
        tauD: tuple[float, ...] | list[float] | None = None,
    ) -> ShapeParams:
        """A copy with some of the diagonals replaced (validated), for randomized trials."""
        data = self.model_dump()
        for name, value in (("M", M), ("B", B), ("K", K), ("tauD", tauD)):
            if value is not None:
                data[name] = tuple(float(v) for v in value)
        return ShapeParams.model_validate(data)

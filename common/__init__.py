"""Shared building blocks: messages, bus, model, controller, simulation, environments."""

from seasnake.common import (
    envs as envs,
)  # registers the seasnake/* gymnasium ids (no simulator import)

"""Shared building blocks: messages, bus, model, controller, simulation, environments."""

from common import envs as envs  # registers the seasnake/* gymnasium ids (no simulator import)

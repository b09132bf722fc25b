"""Shared building blocks: messages, bus, model, controller, simulation, environments."""

"""Shared building blocks: messages, bus, model, controller, simulation, environments.

Importing this package imports nothing else (the ``.pth`` hook of the installed distribution
imports :mod:`seasnake.common.gym_registration` at every interpreter start, so this stays cheap).
"""

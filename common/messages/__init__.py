"""Pydantic headers of every bus message, one module per conversation (see docs/protocol.md)."""

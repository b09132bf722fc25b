"""The one Zenoh error reader and the one connect-with-backoff (common/bus.py)."""

from __future__ import annotations

import threading

import pytest
import zenoh
from conftest import free_port

from seasnake.common.bus import ConnectTimeout, connect_with_backoff, zenoh_error_reason
from seasnake.common.bus_settings import BusSettings


def test_the_rust_source_location_is_cut_from_zenoh_errors() -> None:
    raw = (
        "Unable to connect to any of [Single(tcp/127.0.0.1:1)]!  at /root/.cargo/git/checkouts/"
        "zenoh-9c599d5ef3e0480e/cc83980/zenoh/src/net/runtime/orchestrator.rs:447."
    )
    assert zenoh_error_reason(zenoh.ZError(raw)) == (
        "Unable to connect to any of [Single(tcp/127.0.0.1:1)]!"
    )
    assert zenoh_error_reason(ValueError("")) == "ValueError"


def test_connect_with_backoff_gives_up_at_its_deadline_or_when_stopped(namespace: str) -> None:
    bus = BusSettings(zenoh_connect=[f"tcp/127.0.0.1:{free_port()}"], namespace=namespace)
    with pytest.raises(ConnectTimeout) as info:
        connect_with_backoff(bus, threading.Event(), "test", timeout_s=0.0)
    assert "Unable to connect" in info.value.reason and " at /" not in info.value.reason
    stop = threading.Event()
    stop.set()
    assert connect_with_backoff(bus, stop, "test") is None


def test_connect_with_backoff_returns_a_session_when_a_router_answers(bus_settings) -> None:
    session = connect_with_backoff(bus_settings, threading.Event(), "test", timeout_s=10)
    assert session is not None
    session.close()

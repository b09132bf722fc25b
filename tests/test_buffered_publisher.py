"""The one "buffer while nobody listens, drop oldest" publisher over a real router."""

from __future__ import annotations

import pytest
from processes import wait_until

from seasnake.common.buffered_publisher import BufferedPublisher


def test_buffers_while_nobody_listens_drops_oldest_then_sends_in_order(
    bus_session, namespace: str
) -> None:
    key = f"{namespace}/buffered/test"
    out = BufferedPublisher(bus_session, key, max_pending=3)
    received: list[bytes] = []
    try:
        assert not out.subscribed()
        for i in range(5):
            assert out.put(f"f{i}".encode(), items=10) is False
        assert out.pending == 3 and out.dropped == 2 and out.dropped_items == 20
        assert out.flush() == 0  # nobody listens: nothing leaves, nothing is lost
        sub = bus_session.declare_subscriber(key, lambda s: received.append(s.payload.to_bytes()))
        try:
            wait_until(out.subscribed, 10, what="the matching listener")
            assert out.put(b"f5", items=1) is True  # the buffered ones go first
            wait_until(lambda: len(received) == 4, 10, what="four frames")
            assert received == [b"f2", b"f3", b"f4", b"f5"]
            assert out.pending == 0 and out.sent == 4 and out.sent_items == 31
        finally:
            sub.undeclare()
        wait_until(lambda: not out.subscribed(), 10, what="the subscriber to go")
        assert out.put(b"f6") is False and out.pending == 1
    finally:
        out.close()


def test_a_buffer_of_zero_is_refused(bus_session, namespace: str) -> None:
    with pytest.raises(ValueError, match="max_pending"):
        BufferedPublisher(bus_session, f"{namespace}/x", max_pending=0)

"""The learner's bounded inbox: frames handed from Zenoh's threads to the learner thread.

Zenoh's callbacks only copy a frame in (a full inbox drops the frame and counts it as
``queue_full``), so frames are handled one at a time by one thread, and a flood costs a counter,
not memory. The bound is a frame count and a byte budget for all, and a frame count per sender.
Each frame travels with its *sender*: the identity chunk of the key it came on
(docs/security.md), ``None`` for frames handed in by the process itself.

Fairness (issue 25): every sender has its own FIFO, and :meth:`Inbox.take` serves the senders
round robin, skipping one that is over its bounds:

- **fair share**: a sender whose share of the frames applied from the last ``window_s``
  exceeds ``fair_share / n`` (``n`` = senders served in that window or waiting now) by
  ``slack`` frames waits, even when the learner is idle: an actor sending faster than the
  others gets no more than its share of the updates, whatever it sends (a frame the learner
  rejects is refunded, :meth:`Inbox.refund`: it cost a decode, not an update). A sender whose
  last handled frame was rejected counts neither as one of the ``n`` nor in the total until one
  of its frames is applied again (:meth:`Inbox.applied`): else a screened sender's few applied
  frames froze the others for a whole window (a guest whose noise was rejected after 15 applied
  gradients stopped two honest CartPole actors for 9 s: each was over 1/3 of a total the guest
  no longer added to);
- **rate**: with ``rate`` > 0, a token bucket per sender (``burst`` tokens, ``rate`` per second).

A frame that waits too long goes stale and is rejected by the learner's staleness check, so a
throttled sender's backlog costs one bounded queue, not the honest actors' updates.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Callable

#: ``reject(reason, detail)``: how the inbox reports a frame it refused (the learner's counters).
Reject = Callable[[str, str], None]
#: ``dropped(sender)``: told which sender lost a frame to a full queue (per-actor figures).
Dropped = Callable[[str | None], None]

POLL_S = 0.02  # re-check throttled senders this often while nothing else is eligible


class _Sender:
    __slots__ = ("frames", "refilled_at", "rejected", "served", "tokens")

    def __init__(self, burst: int) -> None:
        self.frames: deque[bytes] = deque()
        self.rejected = False  # its last handled frame was rejected: out of the share count
        self.served: deque[float] = deque()  # monotonic times frames were handed out
        self.tokens = float(burst)
        self.refilled_at = time.monotonic()


class Inbox:
    """Per-sender bounded FIFOs (by count and by bytes), served round robin, safe between
    threads."""

    def __init__(
        self,
        max_frames: int,
        max_bytes: int,
        max_frame_bytes: int,
        *,
        per_sender: int | None = None,
        fair_share: float = 0.0,
        window_s: float = 10.0,
        slack: int = 1,
        rate: float = 0.0,
        burst: int = 16,
        max_senders: int = 1024,
    ) -> None:
        self.max_frames = max_frames
        self.max_bytes = max_bytes
        self.max_frame_bytes = max_frame_bytes
        self.per_sender = per_sender or max_frames
        self.fair_share = fair_share
        self.window_s = window_s
        self.slack = slack
        self.rate = rate
        self.burst = burst
        self.max_senders = max_senders
        self._senders: dict[str | None, _Sender] = {}
        self._order: deque[str | None] = deque()  # round robin over senders with frames
        self._cond = threading.Condition()
        self._bytes = 0
        self._count = 0
        self.throttled = 0  # times a sender with frames was passed over for its bounds

    def submit(
        self,
        frame: bytes,
        reject: Reject,
        sender: str | None = None,
        dropped: Dropped | None = None,
    ) -> bool:
        """Queue one frame; ``False`` (and ``reject`` called) when it is over the frame limit or
        the inbox, or this sender's queue, is full."""
        size = len(frame)
        if size > self.max_frame_bytes:
            reject("too_large", f"{size} bytes")
            return False
        return self._admit(size, sender, reject, dropped, frame)

    def has_room(self, sender: str | None) -> bool:
        """Whether a frame of ``sender`` would be queued now (checked before copying it)."""
        with self._cond:
            state = self._senders.get(sender)
            return self._count < self.max_frames and (
                state is None or len(state.frames) < self.per_sender
            )

    def _admit(
        self, size: int, sender: str | None, reject: Reject, dropped: Dropped | None, frame: bytes
    ) -> bool:
        with self._cond:
            problem = None
            state = self._senders.get(sender)
            if self._bytes + size > self.max_bytes:
                problem = "the learner's queue is over its byte budget"
            elif self._count >= self.max_frames:
                problem = "the learner's queue is full"
            elif state is not None and len(state.frames) >= self.per_sender:
                problem = f"{sender}'s queue is full ({self.per_sender} frames)"
            elif state is None:
                if len(self._senders) >= self.max_senders:
                    self._forget_idle()
                if len(self._senders) >= self.max_senders:
                    problem = "too many senders"
                else:
                    state = self._senders[sender] = _Sender(self.burst)
            if problem is None and state is not None:
                if not state.frames:
                    self._order.append(sender)
                state.frames.append(frame)
                self._bytes += size
                self._count += 1
                self._cond.notify()
                return True
        reject("queue_full", problem or "the learner's queue is full")
        if dropped is not None:
            dropped(sender)
        return False

    def _forget_idle(self) -> None:
        now = time.monotonic()
        for key, state in list(self._senders.items()):
            self._expire(state, now)
            if not state.frames and not state.served:
                del self._senders[key]

    # serving -------------------------------------------------------------------------------
    def _expire(self, state: _Sender, now: float) -> None:
        while state.served and now - state.served[0] > self.window_s:
            state.served.popleft()

    def _eligible(self, state: _Sender, now: float, total: int, active: int) -> bool:
        if self.rate > 0:
            state.tokens = min(
                float(self.burst), state.tokens + (now - state.refilled_at) * self.rate
            )
            state.refilled_at = now
            if state.tokens < 1.0:
                return False
        if self.fair_share > 0 and active > 1:
            return len(state.served) < self.fair_share * total / active + self.slack
        return True

    def _share_counts(self, now: float) -> tuple[int, int]:
        """Frames served in the window and senders sharing it (lock held), rejected ones out."""
        total = active = 0
        for state in self._senders.values():
            self._expire(state, now)
            if not state.rejected:
                total += len(state.served)
                active += bool(state.served or state.frames)
        return total, active

    def _pick(self) -> tuple[bytes, str | None] | None:
        """The next frame by round robin among the eligible senders (lock held)."""
        if not self._order:
            return None
        now = time.monotonic()
        total, active = self._share_counts(now)
        for _ in range(len(self._order)):
            sender = self._order[0]
            self._order.rotate(-1)
            state = self._senders[sender]
            if not self._eligible(state, now, total, active):
                self.throttled += 1
                continue
            frame = state.frames.popleft()
            if not state.frames:
                self._order.remove(sender)
            if self.rate > 0:
                state.tokens -= 1.0
            state.served.append(now)
            self._bytes -= len(frame)
            self._count -= 1
            return frame, sender
        return None

    def take(self, timeout: float | None) -> tuple[bytes, str | None] | None:
        """The next (frame, sender) (``None`` when none was eligible within ``timeout``; 0 = no
        wait)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while True:
                item = self._pick()
                if item is not None:
                    return item
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                # frames of throttled senders: look again soon; none at all: wait for one
                wait = POLL_S if self._order else left
                if left is not None and wait is not None:
                    wait = min(wait, left)
                self._cond.wait(wait)

    def refund(self, sender: str | None) -> None:
        """The last frame handed out for ``sender`` was rejected: it does not count toward its
        share (the share bounds *updates*; a rejected frame only cost a decode)."""
        with self._cond:
            state = self._senders.get(sender)
            if state is not None:
                state.rejected = True
                if state.served:
                    state.served.pop()
                self._cond.notify()

    def applied(self, sender: str | None) -> None:
        """The last frame handed out for ``sender`` was applied: it shares the window again."""
        with self._cond:
            state = self._senders.get(sender)
            if state is not None and state.rejected:
                state.rejected = False
                self._cond.notify()

    def shares(self) -> dict[str, float]:
        """Each sender's share of the frames handed out in the last ``window_s``."""
        with self._cond:
            now = time.monotonic()
            counts: Counter[str] = Counter()
            for sender, state in self._senders.items():
                self._expire(state, now)
                if state.served:
                    counts[str(sender)] = len(state.served)
        total = sum(counts.values())
        return {sender: round(n / total, 4) for sender, n in counts.items()} if total else {}

    def empty(self) -> bool:
        """No frame may be handed out now (none queued, or only throttled senders' frames)."""
        with self._cond:
            if not self._order:
                return True
            now = time.monotonic()
            total, active = self._share_counts(now)
            return not any(
                self._eligible(self._senders[sender], now, total, active) for sender in self._order
            )

    def __len__(self) -> int:
        with self._cond:
            return self._count

    @property
    def queued_bytes(self) -> int:
        with self._cond:
            return self._bytes

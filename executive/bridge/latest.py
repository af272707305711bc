"""The newest message of a best-effort stream: a ring of one, filled on zenoh's thread.

A late state or image is worth nothing once a newer one is there, so a subscriber keeps only the
newest payload and when it arrived; the callback stores bytes and returns (decoding happens on
the reader's thread). Readers either take what is new since their last look, or wait for a
message newer than one they have.
"""

from __future__ import annotations

import threading
import time

import zenoh


class Latest:
    """Newest payload, arrival time (``time.monotonic()``) and a running count of arrivals."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._payload: bytes | None = None
        self._at = 0.0
        self._count = 0
        self._taken = 0
        self.max_gap = 0.0  # s: the longest wait between two arrivals so far

    def put(self, sample: zenoh.Sample) -> None:
        """The subscriber callback: store and return."""
        payload = sample.payload.to_bytes()
        now = time.monotonic()
        with self._cond:
            if self._count:
                self.max_gap = max(self.max_gap, now - self._at)
            self._payload, self._at = payload, now
            self._count += 1
            self._cond.notify_all()

    def replace(self, payload: bytes) -> None:
        """Put ``payload`` in the slot as if it had just arrived (tests feed bad messages this way)."""
        with self._cond:
            self._payload, self._at = payload, time.monotonic()
            self._count += 1

    def wait_new(self, timeout: float) -> bool:
        """Wait up to ``timeout`` for a payload that :meth:`take_new` has not returned yet."""
        with self._cond:
            return self._cond.wait_for(lambda: self._count > self._taken, timeout)

    def take_new(self) -> tuple[bytes, float] | None:
        """The newest payload and its arrival time, if it arrived after the previous call."""
        with self._cond:
            if self._payload is None or self._taken == self._count:
                return None
            self._taken = self._count
            return self._payload, self._at

    def wait_newer(self, than: int, timeout: float) -> tuple[bytes, float, int] | None:
        """The newest payload once more than ``than`` have arrived (None after ``timeout``)."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._count > than, timeout):
                return None
            return self._payload, self._at, self._count

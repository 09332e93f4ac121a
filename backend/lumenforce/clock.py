"""Injectable clocks: what the live loop, the jog deadman and the monitoring watchdog (and the
twin) read the time from and wait on, so that tests can move time themselves.

`SYSTEM_CLOCK` is the real one. `FakeClock` moves only when `advance(dt_s)` is called, so a
test can jog, step past the deadman and see the robot stopped without sleeping; its
`wait_for_sleepers(n)` tells the test that the threads under test are parked before it
advances.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

# FakeClock.wait polls for event.set() (which does not notify its Condition) this often (real s)
_POLL_S = 0.002


class Clock(Protocol):
    """A source of time and a way to wait on it."""

    def monotonic(self) -> float:
        """Seconds that never go back (for intervals and deadlines)."""
        ...

    def time(self) -> float:
        """Wall time (unix s)."""
        ...

    def wait(self, event: threading.Event, timeout_s: float | None) -> bool:
        """Like event.wait: True once the event is set, False when timeout_s of this clock's
        time has passed first (None: wait for the event only)."""
        ...


class SystemClock:
    """The real clock: time.monotonic, time.time and event.wait."""

    def monotonic(self) -> float:
        return time.monotonic()

    def time(self) -> float:
        return time.time()

    def wait(self, event: threading.Event, timeout_s: float | None) -> bool:
        return event.wait(timeout_s)


SYSTEM_CLOCK: Clock = SystemClock()


class _Sleeper:
    """One thread blocked in FakeClock.wait: its event and its deadline (fake monotonic s)."""

    __slots__ = ("event", "deadline_s")

    def __init__(self, event: threading.Event, deadline_s: float | None) -> None:
        self.event, self.deadline_s = event, deadline_s


class FakeClock:
    """A clock that moves only on `advance(dt_s)` (for tests and stand-in devices).

    monotonic_s / unix_s: the readings at construction; both move together. A thread in
    `wait()` returns when its event is set or when `advance` brings the time to its deadline.
    """

    def __init__(self, monotonic_s: float = 1000.0, unix_s: float = 1_700_000_000.0) -> None:
        self._cond = threading.Condition()
        self._monotonic_s = float(monotonic_s)
        self._unix_offset_s = float(unix_s) - float(monotonic_s)
        self._sleepers: list[_Sleeper] = []

    def monotonic(self) -> float:
        with self._cond:
            return self._monotonic_s

    def time(self) -> float:
        with self._cond:
            return self._monotonic_s + self._unix_offset_s

    def advance(self, dt_s: float) -> None:
        """Move time forward by dt_s (>= 0) and wake every waiter whose deadline has come."""
        if not dt_s >= 0.0:
            raise ValueError(f"a clock moves forward only: dt_s must be >= 0, got {dt_s}")
        with self._cond:
            self._monotonic_s += float(dt_s)
            self._cond.notify_all()

    def wait(self, event: threading.Event, timeout_s: float | None) -> bool:
        """Block until the event is set (True) or this clock reaches now + timeout_s (False)."""
        with self._cond:
            deadline_s = None if timeout_s is None else self._monotonic_s + max(0.0, timeout_s)
            sleeper = _Sleeper(event, deadline_s)
            self._sleepers.append(sleeper)
            self._cond.notify_all()  # for wait_for_sleepers
            try:
                while not event.is_set():
                    if deadline_s is not None and self._monotonic_s >= deadline_s:
                        return False
                    # polling: event.set() does not notify this Condition (advance() does)
                    self._cond.wait(_POLL_S)
                return True
            finally:
                self._sleepers.remove(sleeper)
                self._cond.notify_all()

    def _parked(self) -> int:
        """Waiters that nothing but a later advance() or event.set() will wake (a waiter
        whose event is set or whose deadline has come is about to return: not counted)."""
        return sum(1 for s in self._sleepers if not s.event.is_set()
                   and (s.deadline_s is None or self._monotonic_s < s.deadline_s))

    @property
    def sleepers(self) -> int:
        """How many threads are parked in wait() now (see wait_for_sleepers)."""
        with self._cond:
            return self._parked()

    def wait_for_sleepers(self, n: int, timeout_s: float = 10.0) -> None:
        """Return once at least n threads are parked in wait(): blocked on an event that is not
        set, with a deadline still ahead. A test calls it before advance() (so the threads have
        reached their wait) and after (so they have done their work and parked again).
        Raises TimeoutError after timeout_s of real time."""
        end_s = time.monotonic() + timeout_s
        with self._cond:
            while self._parked() < n:
                left_s = end_s - time.monotonic()
                if left_s <= 0.0:
                    raise TimeoutError(f"{self._parked()} of {n} threads parked in "
                                       f"FakeClock.wait within {timeout_s} s")
                # polling: an event being set or cleared elsewhere does not notify this
                self._cond.wait(min(left_s, _POLL_S * 5))

"""The clocks: FakeClock wakes a waiter when advanced to its deadline (never before), when its
event is set, and only then with no timeout; SystemClock is time.monotonic/time.time/wait."""

from __future__ import annotations

import threading
import time

import pytest

from lumenforce.clock import SYSTEM_CLOCK, Clock, FakeClock, SystemClock


class Waiter:
    """A thread in clock.wait(event, timeout_s); result: what wait returned (None: waiting)."""

    def __init__(self, clock: FakeClock, timeout_s: float | None) -> None:
        self.event = threading.Event()
        self.result: bool | None = None
        self.returned = threading.Event()
        self.thread = threading.Thread(target=self._run, args=(clock, timeout_s), daemon=True)
        self.thread.start()

    def _run(self, clock: FakeClock, timeout_s: float | None) -> None:
        self.result = clock.wait(self.event, timeout_s)
        self.returned.set()

    def join(self) -> bool | None:
        assert self.returned.wait(10.0), "the waiter did not return"
        return self.result


def test_readings_start_where_told_and_move_together():
    clock = FakeClock(monotonic_s=5.0, unix_s=1_000.0)
    assert (clock.monotonic(), clock.time()) == (5.0, 1_000.0)
    clock.advance(0.25)
    assert (clock.monotonic(), clock.time()) == (5.25, 1_000.25)
    with pytest.raises(ValueError, match="forward"):
        clock.advance(-0.1)
    assert clock.monotonic() == 5.25


def test_advance_wakes_a_waiter_at_its_deadline_not_before():
    clock = FakeClock()
    waiter = Waiter(clock, 0.3)
    clock.wait_for_sleepers(1)
    clock.advance(0.2999)
    assert clock.sleepers == 1
    assert not waiter.returned.wait(0.05)  # 50 ms of real time: still short of the deadline
    clock.advance(0.0001)  # exactly the deadline
    assert waiter.join() is False
    assert clock.sleepers == 0


def test_advance_past_the_deadline_wakes_it_too():
    clock = FakeClock()
    waiter = Waiter(clock, 0.3)
    clock.wait_for_sleepers(1)
    clock.advance(7.0)
    assert waiter.join() is False


def test_setting_the_event_wakes_a_waiter_without_advancing():
    clock = FakeClock()
    waiter = Waiter(clock, 5.0)
    clock.wait_for_sleepers(1)
    waiter.event.set()
    assert waiter.join() is True
    assert clock.monotonic() == 1000.0


def test_no_timeout_waits_for_the_event_only():
    clock = FakeClock()
    waiter = Waiter(clock, None)
    clock.wait_for_sleepers(1)
    clock.advance(1e6)
    assert clock.sleepers == 1 and not waiter.returned.is_set()
    waiter.event.set()
    assert waiter.join() is True


def test_a_set_event_or_a_zero_timeout_returns_at_once():
    clock, event = FakeClock(), threading.Event()
    assert clock.wait(event, 0.0) is False
    assert clock.wait(event, -1.0) is False
    event.set()
    assert clock.wait(event, None) is True
    assert clock.wait(event, 0.0) is True


def test_several_waiters_wake_each_at_its_own_deadline():
    clock = FakeClock()
    waiters = {timeout: Waiter(clock, timeout) for timeout in (0.1, 0.5, 1.0)}
    forever = Waiter(clock, None)
    clock.wait_for_sleepers(4)
    clock.advance(0.1)
    assert waiters[0.1].join() is False
    clock.wait_for_sleepers(3)
    assert not waiters[0.5].returned.is_set() and not waiters[1.0].returned.is_set()
    clock.advance(0.6)  # past 0.5, short of 1.0
    assert waiters[0.5].join() is False
    clock.wait_for_sleepers(2)
    assert not waiters[1.0].returned.is_set()
    clock.advance(0.3)
    assert waiters[1.0].join() is False
    assert clock.sleepers == 1 and not forever.returned.is_set()
    forever.event.set()
    assert forever.join() is True


def test_a_waiter_whose_deadline_came_is_not_counted_as_parked():
    """After advance() the woken waiter no longer counts, even before its thread has run, so
    wait_for_sleepers(1) waits for a thread to park again rather than return at once."""
    clock = FakeClock()
    waiter = Waiter(clock, 0.1)
    clock.wait_for_sleepers(1)
    clock.advance(0.1)
    assert clock.sleepers == 0
    waiter.join()
    with pytest.raises(TimeoutError, match="0 of 1"):
        clock.wait_for_sleepers(1, timeout_s=0.05)


def test_the_system_clock_is_the_real_one():
    assert isinstance(SYSTEM_CLOCK, SystemClock)
    clock: Clock = SYSTEM_CLOCK
    before_mono, before_unix = time.monotonic(), time.time()
    mono, unix = clock.monotonic(), clock.time()
    assert before_mono <= mono <= time.monotonic()
    assert before_unix - 1.0 <= unix <= time.time() + 1.0
    event = threading.Event()
    start = time.monotonic()
    assert clock.wait(event, 0.02) is False
    assert time.monotonic() - start >= 0.019
    event.set()
    assert clock.wait(event, None) is True

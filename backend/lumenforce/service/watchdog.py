"""The monitoring watchdog: the robot moves only while its forces are being watched.

If no analysed frame has been published for `timeout_s` (RIG.toml [safety] monitor_timeout_s,
0.5 s by default) the robot is stopped and insertion refused (retraction and rotation stay
allowed), an alarm names the stage that stalls (waiting for the camera, analysing frame N,
publishing), and health says so; all of it clears when frames flow again. Before the first
analysed frame the forces are unknown: insertion is refused from the start.

It runs on a thread of its own and reads plain attributes of the loop; it shares no lock with
configuration, storage or analysis.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

from lumenforce.clock import SYSTEM_CLOCK, Clock
from lumenforce.service.jog import JogController


@dataclass(frozen=True)
class MonitorState:
    """ok: frames flow; frame_age_s: since the last analysed frame was published (None: none
    yet, then counted from the start); stage: what the frame worker is doing; message: the
    alarm's text ("" when ok)."""

    ok: bool
    frame_age_s: float | None
    stage: str
    message: str


class MonitorWatchdog:
    """Watches `last_frame_s()` (monotonic time of the newest published frame, None before
    any) and `stage()` every period_s of `clock` (which it also reads the age from); stalls go
    to `jog.set_monitor_block` and `on_change(active, message)`."""

    def __init__(self, last_frame_s: Callable[[], float | None], stage: Callable[[], str],
                 jog: JogController, on_change: Callable[[bool, str], None], timeout_s: float,
                 period_s: float = 0.05, clock: Clock = SYSTEM_CLOCK) -> None:
        if not timeout_s > 0 or not period_s > 0:
            raise ValueError(f"timeout_s {timeout_s} and period_s {period_s} must be > 0")
        self._last_frame_s, self._stage = last_frame_s, stage
        self._jog, self._on_change = jog, on_change
        self.timeout_s, self.period_s = float(timeout_s), float(period_s)
        self._clock = clock
        self._started_s = clock.monotonic()
        self._stalled = False
        self._waiting = False  # blocked since start(), before the first frame
        self._state = MonitorState(False, None, "starting", "")
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.stalls = 0

    def check(self) -> MonitorState:
        """One look (what the thread does every period_s): block or release."""
        now, last = self._clock.monotonic(), self._last_frame_s()
        age = now - (self._started_s if last is None else last)
        stage = self._stage()
        if age > self.timeout_s:
            what = ("no analysed frame yet" if last is None
                    else f"no analysed frame for {age:.1f} s")
            message = (f"monitoring stalled: {what} ({stage}); the robot is stopped and "
                       "insertion refused until frames flow again")
            if not self._stalled:
                self._stalled = True
                self.stalls += 1
                self._jog.set_monitor_block(message)
                self._jog.stop()
                self._on_change(True, message)
            self._state = MonitorState(False, None if last is None else age, stage, message)
        elif last is None:  # starting: insertion stays refused until the first frame
            self._state = MonitorState(False, None, stage, "waiting for the first analysed "
                                       "frame; insertion refused until then")
        else:
            if self._stalled or self._waiting:
                self._jog.set_monitor_block(None)
                if self._stalled:
                    self._on_change(False, "monitoring: frames flow again")
                self._stalled = self._waiting = False
            self._state = MonitorState(True, age, stage, "")
        return self._state

    @property
    def state(self) -> MonitorState:
        return self._state

    def start(self) -> None:
        """Block insertion until the first frame, then watch on a thread."""
        self._jog.set_monitor_block("monitoring not started: no analysed frame yet")
        self._waiting = True
        self._thread = threading.Thread(target=self._run, name="lumenforce-monitor",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._clock.wait(self._stop, self.period_s):
            try:
                self.check()
            except Exception:  # noqa: BLE001 - the watchdog must outlive any one failure
                self._jog.stop()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)

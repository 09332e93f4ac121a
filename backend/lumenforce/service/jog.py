"""The operator's jog pad behind the robot: velocity checks, a deadman, a latched emergency stop
and the insertion restraints (the paper's restrained force control, and a stalled monitor).

A jog runs only while it is renewed: `deadman_s` (0.3 s) after the last `jog()` a watchdog
thread stops the robot. An emergency stop latches until `reset()`. With `stop_on_limit`, a
frame whose maximal contact force exceeds `cf_limit_N` blocks positive insertion (a running
insertion is stopped, rotation kept) until a frame's force falls below the limit; retraction
and rotation stay accepted. With `stop_on="upper"` the block acts already when the upper bound
of a contact's 90 % interval (f_hi_N) passes the limit (the amber "may exceed" alarm), and
lasts until it falls below; an unknown bound (NaN) never blocks. `set_monitor_block(reason)`
(the monitoring watchdog: no analysed frame for too long) stops the robot and blocks
insertion until it is lifted.

`estop()` and `stop()` take no lock and wait for nothing but the robot's own (non-blocking)
command: a jog that is being applied meanwhile notices them after its command and undoes it.
The deadman thread's lock is held only around robot commands, never by configuration,
storage or analysis. The deadman reads and waits on `clock` (a FakeClock in tests).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

from lumenforce.clock import SYSTEM_CLOCK, Clock
from lumenforce.devices.protocols import Robot, RobotLimits, VelocityCommand
from lumenforce.errors import FieldError, LumenForceError

from .config import STOP_ON

ESTOP_MESSAGE = "emergency stop from the operator"


class JogError(LumenForceError):
    """Base of the jog controller's refusals."""


class JogValueError(JogError, FieldError):
    """A jog velocity that is not acceptable (not finite, beyond the robot's limit)."""


class JogStateError(JogError, RuntimeError):
    """A jog refused in the present state (emergency stop latched, insertion blocked)."""


@dataclass(frozen=True)
class JogState:
    """What the jog pad shows: whether a jog is live, the latched estop, the CF restraint,
    the last commanded velocities (mm/s, deg/s), the last frame's maximal CF (N) and a
    message saying why motion is restricted (empty when it is not); stop_on: what must pass
    the limit to block insertion ("estimate" or "upper"), last_cf_hi_N: the last frame's
    largest known upper bound of a contact's CF (N)."""

    jog_active: bool
    estop: bool
    insert_blocked: bool
    command_insertion_mm_s: float
    command_rotation_deg_s: float
    last_cf_N: float | None
    cf_limit_N: float
    stop_on_limit: bool
    message: str
    stop_on: str = "estimate"
    last_cf_hi_N: float | None = None


class JogController:
    """Thread-safe jog front end of a `Robot` (see the module docstring)."""

    def __init__(self, robot: Robot, limits: RobotLimits, cf_limit_N: float,
                 stop_on_limit: bool, deadman_s: float = 0.3,
                 clock: Clock = SYSTEM_CLOCK, stop_on: str = "estimate") -> None:
        if not (math.isfinite(deadman_s) and deadman_s > 0.0):
            raise JogValueError("deadman_s", f"must be > 0, got {deadman_s}")
        self._robot = robot
        self._limits = limits
        self._deadman_s = float(deadman_s)
        self._clock = clock
        self._lock = threading.RLock()
        self._wake = threading.Event()
        self._closed = False
        self._deadline: float | None = None
        self._command = (0.0, 0.0)
        self._estop = False
        self._stops = 0  # stop()/estop() calls so far: a jog applied meanwhile is undone
        self._blocked = False
        self._monitor_block: str | None = None  # why the monitoring watchdog blocks insertion
        self._last_cf: float | None = None
        self._last_cf_hi: float | None = None  # the last frame's largest finite f_hi_N
        self._cf_limit = 0.0
        self._stop_on_limit = True
        self._stop_on = "estimate"
        self.set_safety(cf_limit_N, stop_on_limit, stop_on)
        self.lapses = 0  # deadman expiries (for health and tests)
        self._thread = threading.Thread(target=self._watch, name="jog-deadman", daemon=True)
        self._thread.start()

    @property
    def deadman_s(self) -> float:
        return self._deadman_s

    @property
    def limits(self) -> RobotLimits:
        return self._limits

    def _check(self, axis: str, value: float, limit: float, unit: str) -> float:
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise JogValueError(axis, f"must be a number, got {value!r}") from None
        if not math.isfinite(number):
            raise JogValueError(axis, f"must be finite, got {number}")
        if abs(number) > limit:
            raise JogValueError(axis, f"{number:g} {unit} is beyond the robot's limit "
                                f"of +/-{limit:g} {unit}")
        return number

    def jog(self, insertion_mm_s: float, rotation_deg_s: float) -> VelocityCommand:
        """Command velocities (mm/s, deg/s) and renew the deadman. Raises JogValueError for
        a value beyond the limits, JogStateError while the estop is latched or when
        insertion is blocked by the CF limit; device errors pass through."""
        ins = self._check("insertion_mm_s", insertion_mm_s,
                          self._limits.max_insertion_mm_s, "mm/s")
        rot = self._check("rotation_deg_s", rotation_deg_s,
                          self._limits.max_rotation_deg_s, "deg/s")
        with self._lock:
            stops = self._stops
            if self._estop:
                raise JogStateError("emergency stop is latched: reset the robot first "
                                    "(POST /api/robot/reset)")
            if ins > 0.0 and (self._blocked or self._monitor_block):
                raise JogStateError(self._blocked_message() + "; only retraction "
                                    "(insertion_mm_s <= 0) and rotation are accepted")
            command = self._robot.command_velocity(ins, rot)
            moving = ins != 0.0 or rot != 0.0
            self._command = (command.insertion_mm_s, command.rotation_deg_s)
            self._deadline = self._clock.monotonic() + self._deadman_s if moving else None
            if self._stops != stops:  # a stop or an e-stop came while this was applied
                self._deadline, self._command = None, (0.0, 0.0)
                if self._estop:
                    self._robot.emergency_stop(ESTOP_MESSAGE)
                    raise JogStateError("emergency stop is latched: reset the robot first "
                                        "(POST /api/robot/reset)")
                self._robot.stop()
                return VelocityCommand(0.0, 0.0, "stopped while this jog was applied")
        self._wake.set()
        return command

    def stop(self) -> None:
        """Ramp both axes to zero and end the jog (no lock: never waits for a jog)."""
        self._stops += 1
        self._robot.stop()
        self._deadline, self._command = None, (0.0, 0.0)

    def estop(self, message: str = "") -> None:
        """Stop at once (the robot's emergency stop) and latch until reset (no lock: never
        waits for a jog, which sees the latch after its command and undoes it)."""
        self._estop = True
        self._stops += 1
        self._robot.emergency_stop(message or ESTOP_MESSAGE)
        self._deadline, self._command = None, (0.0, 0.0)

    def reset(self) -> None:
        """Release the latched emergency stop (and the robot's own latch)."""
        with self._lock:
            self._robot.reset()
            self._estop = False

    def set_monitor_block(self, reason: str | None) -> None:
        """The monitoring watchdog's verdict: with a reason (no analysed frame for too long)
        the robot is stopped and insertion refused; None lifts the block."""
        if reason is not None and self._monitor_block is None:
            self._monitor_block = reason
            self.stop()
        self._monitor_block = reason

    def on_cf(self, max_f_N: float, over_limit: bool = False,
              max_f_hi_N: float = math.nan) -> None:
        """One analysed frame's maximal contact force (N) and the largest upper bound of its
        contacts' 90 % intervals (N, NaN: none known). A finite force above the limit (with
        stop_on="upper" also a finite bound above it) blocks insertion (stopping a running
        one) when stop_on_limit is set; a frame within it releases the block. A NaN force
        (no wire, no solution) changes nothing. `over_limit` is the loop's verdict; the
        controller compares against its own limit so that a safety change applies at once."""
        force = float(max_f_N)
        if not math.isfinite(force):
            return
        upper = float(max_f_hi_N)
        with self._lock:
            self._last_cf = force
            self._last_cf_hi = upper if math.isfinite(upper) else None
            was = self._blocked
            self._blocked = self._over() and self._stop_on_limit
            if self._blocked and not was and self._command[0] > 0.0 and not self._estop:
                command = self._robot.command_velocity(0.0, self._command[1])
                self._command = (command.insertion_mm_s, command.rotation_deg_s)

    def _over(self) -> bool:
        """Whether the last frame's force (or with stop_on="upper" its known upper bound)
        is over the limit (False before any frame)."""
        if self._last_cf is None:
            return False
        if self._last_cf > self._cf_limit:
            return True
        return (self._stop_on == "upper" and self._last_cf_hi is not None
                and self._last_cf_hi > self._cf_limit)

    def set_safety(self, cf_limit_N: float, stop_on_limit: bool,
                   stop_on: str | None = None) -> None:
        """Change the CF limit (N), whether it stops insertion and on what ("estimate":
        the estimated CF, "upper": the upper bound of its 90 % interval; None: unchanged)."""
        if not (math.isfinite(cf_limit_N) and cf_limit_N > 0.0):
            raise JogValueError("cf_limit_N", f"must be > 0, got {cf_limit_N}")
        if stop_on is not None and stop_on not in STOP_ON:
            raise JogValueError("stop_on", f"must be one of {', '.join(STOP_ON)}, "
                                f"got {stop_on!r}")
        with self._lock:
            self._cf_limit = float(cf_limit_N)
            self._stop_on_limit = bool(stop_on_limit)
            if stop_on is not None:
                self._stop_on = stop_on
            self._blocked = self._stop_on_limit and self._over()

    def _blocked_message(self) -> str:
        if self._monitor_block:
            return f"insertion blocked: {self._monitor_block}"
        cf = self._last_cf if self._last_cf is not None else math.nan
        if cf > self._cf_limit or self._last_cf_hi is None:
            return (f"insertion blocked: contact force {cf:.3f} N is over the limit "
                    f"{self._cf_limit:g} N")
        return (f"insertion blocked: contact force may exceed the limit {self._cf_limit:g} N "
                f"({cf:.3f} N, up to {self._last_cf_hi:.3f} N (90 %))")

    def state(self) -> JogState:
        """What the jog pad shows (no lock: a snapshot of plain attributes)."""
        if self._estop:
            message = "emergency stop latched: reset to move"
        elif self._blocked or self._monitor_block:
            message = self._blocked_message()
        else:
            message = ""
        command = self._command
        return JogState(self._deadline is not None, self._estop,
                        self._blocked or self._monitor_block is not None, command[0],
                        command[1], self._last_cf, self._cf_limit, self._stop_on_limit,
                        message, self._stop_on, self._last_cf_hi)

    def check_deadman(self) -> float | None:
        """Stop the robot if the deadman has lapsed (what the watchdog thread runs); the
        seconds left until it lapses, None when no jog is live."""
        deadline, now = self._deadline, self._clock.monotonic()  # no lock: never waits for a jog
        if deadline is None:
            return None
        if now < deadline:
            return deadline - now
        self.lapses += 1
        try:
            self._robot.stop()
        except LumenForceError:
            pass  # the device's failure is reported by the loop's health
        if self._deadline == deadline:  # not renewed meanwhile (a renewal moves it on)
            self._deadline, self._command = None, (0.0, 0.0)
        return None

    def _watch(self) -> None:
        """Stop the robot when the deadman lapses: sleep on the clock until the deadline or a
        renewal (jog and close set _wake; a stop only clears the deadline, seen on waking)."""
        while True:
            self._wake.clear()  # before the checks: a renewal or close after it ends the wait
            with self._lock:
                if self._closed:
                    return
            remaining = self.check_deadman()
            self._clock.wait(self._wake, remaining)

    def close(self) -> None:
        """Stop the robot and the watchdog."""
        with self._lock:
            self._closed = True
            self._deadline = None
        self._wake.set()
        self._thread.join(timeout=2.0)
        try:
            self._robot.stop()
        except LumenForceError:
            pass

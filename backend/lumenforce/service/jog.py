"""The operator's jog pad behind the robot: velocity checks, a deadman, a latched emergency stop
and the contact-force restraint (the paper's restrained force control).

A jog runs only while it is renewed: `deadman_s` (0.3 s) after the last `jog()` a watchdog
thread stops the robot. An emergency stop latches until `reset()`. With `stop_on_limit`, a
frame whose maximal contact force exceeds `cf_limit_n` blocks positive insertion (a running
insertion is stopped, rotation kept) until a frame's force falls below the limit; retraction
and rotation stay accepted.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from lumenforce.devices.protocols import Robot, RobotLimits, VelocityCommand
from lumenforce.errors import FieldError, LumenForceError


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
    message saying why motion is restricted (empty when it is not)."""

    jog_active: bool
    estop: bool
    insert_blocked: bool
    command_insertion_mm_s: float
    command_rotation_deg_s: float
    last_cf_N: float | None
    cf_limit_N: float
    stop_on_limit: bool
    message: str


class JogController:
    """Thread-safe jog front end of a `Robot` (see the module docstring)."""

    def __init__(self, robot: Robot, limits: RobotLimits, cf_limit_n: float,
                 stop_on_limit: bool, deadman_s: float = 0.3,
                 clock: Callable[[], float] = time.monotonic) -> None:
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
        self._blocked = False
        self._last_cf: float | None = None
        self._cf_limit = 0.0
        self._stop_on_limit = True
        self.set_safety(cf_limit_n, stop_on_limit)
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
            if self._estop:
                raise JogStateError("emergency stop is latched: reset the robot first "
                                    "(POST /api/robot/reset)")
            if self._blocked and ins > 0.0:
                raise JogStateError(self._blocked_message() + "; only retraction "
                                    "(insertion_mm_s <= 0) and rotation are accepted")
            command = self._robot.command_velocity(ins, rot)
            self._command = (command.insertion_mm_s, command.rotation_deg_s)
            moving = ins != 0.0 or rot != 0.0
            self._deadline = self._clock() + self._deadman_s if moving else None
        self._wake.set()
        return command

    def stop(self) -> None:
        """Ramp both axes to zero and end the jog."""
        with self._lock:
            self._deadline = None
            self._command = (0.0, 0.0)
            self._robot.stop()

    def estop(self) -> None:
        """Stop at once (the robot's emergency stop when it has one) and latch until reset."""
        with self._lock:
            self._estop = True
            self._deadline = None
            self._command = (0.0, 0.0)
            emergency = getattr(self._robot, "emergency_stop", None)
            if callable(emergency):
                emergency("emergency stop from the operator")
            else:
                self._robot.stop()

    def reset(self) -> None:
        """Release the latched emergency stop (and the robot's own latch)."""
        with self._lock:
            reset = getattr(self._robot, "reset", None)
            if callable(reset):
                reset()
            self._estop = False

    def on_cf(self, max_f_n: float, over_limit: bool = False) -> None:
        """One analysed frame's maximal contact force (N). A finite force above the limit
        blocks insertion (stopping a running one) when stop_on_limit is set; a finite force
        at or below it releases the block. NaN (no wire, no solution) changes nothing.
        `over_limit` is the loop's verdict; the controller compares against its own limit so
        that a safety change applies at once."""
        force = float(max_f_n)
        if not math.isfinite(force):
            return
        with self._lock:
            self._last_cf = force
            over = force > self._cf_limit
            was = self._blocked
            self._blocked = over and self._stop_on_limit
            if self._blocked and not was and self._command[0] > 0.0 and not self._estop:
                command = self._robot.command_velocity(0.0, self._command[1])
                self._command = (command.insertion_mm_s, command.rotation_deg_s)

    def set_safety(self, cf_limit_n: float, stop_on_limit: bool) -> None:
        """Change the CF limit (N) and whether it stops insertion."""
        if not (math.isfinite(cf_limit_n) and cf_limit_n > 0.0):
            raise JogValueError("cf_limit_N", f"must be > 0, got {cf_limit_n}")
        with self._lock:
            self._cf_limit = float(cf_limit_n)
            self._stop_on_limit = bool(stop_on_limit)
            if not stop_on_limit:
                self._blocked = False
            elif self._last_cf is not None:
                self._blocked = self._last_cf > self._cf_limit

    def _blocked_message(self) -> str:
        cf = self._last_cf if self._last_cf is not None else math.nan
        return (f"insertion blocked: contact force {cf:.3f} N is over the limit "
                f"{self._cf_limit:g} N")

    def state(self) -> JogState:
        with self._lock:
            if self._estop:
                message = "emergency stop latched: reset to move"
            elif self._blocked:
                message = self._blocked_message()
            else:
                message = ""
            return JogState(self._deadline is not None, self._estop, self._blocked,
                            self._command[0], self._command[1], self._last_cf,
                            self._cf_limit, self._stop_on_limit, message)

    def check_deadman(self) -> float | None:
        """Stop the robot if the deadman has lapsed (what the watchdog thread runs); the
        seconds left until it lapses, None when no jog is live."""
        with self._lock:
            deadline, now = self._deadline, self._clock()
            if deadline is None:
                return None
            if now < deadline:
                return deadline - now
            self._deadline = None
            self._command = (0.0, 0.0)
            self.lapses += 1
            try:
                self._robot.stop()
            except LumenForceError:
                pass  # the device's failure is reported by the loop's health
            return None

    def _watch(self) -> None:
        """Stop the robot when the deadman lapses."""
        while True:
            with self._lock:
                if self._closed:
                    return
            remaining = self.check_deadman()
            self._wake.wait(None if remaining is None else min(remaining, 0.05))
            self._wake.clear()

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

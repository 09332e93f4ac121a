"""Simulated 2-DOF guidewire robot: acceleration-limited velocity ramps on an explicit clock.

Each axis (insertion in mm, rotation in deg) ramps towards its commanded velocity at the
acceleration limit (a trapezoidal profile) and its position is integrated exactly. Travel limits
stop the axis on the limit; an emergency stop or an injected fault latches until `reset()`.
There are no threads: the owner calls `advance(dt_s)`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lumenforce.devices.protocols import (
    DeviceStateError,
    DeviceStatus,
    DeviceValueError,
    RobotLimits,
    RobotState,
    RobotTelemetry,
    VelocityCommand,
    clamp_axis,
    require_finite,
)


@dataclass(frozen=True)
class Encoder:
    """Dynamixel XH430 odometry: 4096 ticks/rev, Present Velocity in units of 0.229 rpm.

    Insertion goes through a friction roller of diameter `roller_diameter_mm` (no slip).
    """

    ticks_per_rev: int = 4096
    roller_diameter_mm: float = 10.0
    velocity_unit_rpm: float = 0.229

    @property
    def insertion_mm_per_tick(self) -> float:
        return math.pi * self.roller_diameter_mm / self.ticks_per_rev

    @property
    def rotation_deg_per_tick(self) -> float:
        return 360.0 / self.ticks_per_rev

    @property
    def insertion_mm_s_per_unit(self) -> float:
        return self.velocity_unit_rpm / 60.0 * math.pi * self.roller_diameter_mm

    @property
    def rotation_deg_s_per_unit(self) -> float:
        return self.velocity_unit_rpm / 60.0 * 360.0


def _quantise(value: float, step: float | None) -> float:
    return value if step is None else round(value / step) * step


@dataclass
class _Axis:
    """One velocity-controlled axis; position/velocity in `unit` and `unit`/s."""

    name: str
    unit: str
    max_speed: float
    accel: float
    lo: float | None
    hi: float | None
    x: float
    v: float = 0.0
    target: float = 0.0
    pinned: str | None = None  # "min" or "max" after the axis stopped on a travel limit

    def request(self, value: float) -> tuple[float, list[str]]:
        """Clamp a requested velocity (clamp_axis); the accepted value and the reasons."""
        return clamp_axis(self.name, self.unit, value, self.max_speed, self.x, self.lo, self.hi)

    def apply(self, value: float) -> None:
        self.target = value
        if (self.pinned == "max" and value < 0.0) or (self.pinned == "min" and value > 0.0):
            self.pinned = None

    def integrate(self, dt_s: float) -> None:
        """Ramp v towards target at `accel` for dt_s and integrate x exactly."""
        dv = self.target - self.v
        t_ramp = abs(dv) / self.accel
        if t_ramp >= dt_s:
            a = math.copysign(self.accel, dv)
            self.x += self.v * dt_s + 0.5 * a * dt_s * dt_s
            self.v += a * dt_s
        else:
            self.x += 0.5 * (self.v + self.target) * t_ramp + self.target * (dt_s - t_ramp)
            self.v = self.target
        if self.hi is not None and (self.x > self.hi or (self.x == self.hi and self.v > 0.0)):
            self.x, self.v, self.target, self.pinned = self.hi, 0.0, 0.0, "max"
        elif self.lo is not None and (self.x < self.lo or (self.x == self.lo and self.v < 0.0)):
            self.x, self.v, self.target, self.pinned = self.lo, 0.0, 0.0, "min"

    def limit_message(self) -> str:
        bound = self.hi if self.pinned == "max" else self.lo
        return f"{self.name} stopped at travel {self.pinned} {bound:g} {self.unit}"


class SimulatedRobot:
    """Digital twin of the robot; implements `Robot`.

    limits: speed/acceleration/travel limits. clock_s: initial time (s). insertion_mm,
    rotation_deg: initial position. encoder: quantise telemetry like the XH430 (None = ideal).
    command_latency_s: delay (s) between `command_velocity` and the axes reacting (bus round trip).
    """

    def __init__(self, limits: RobotLimits | None = None, clock_s: float = 0.0, *,
                 insertion_mm: float = 0.0, rotation_deg: float = 0.0,
                 encoder: Encoder | None = None, command_latency_s: float = 0.0,
                 name: str = "robot") -> None:
        self._limits = limits if limits is not None else RobotLimits()
        lim = self._limits
        self._clock_s = require_finite("clock_s", clock_s)
        self._latency_s = require_finite("command_latency_s", command_latency_s)
        if self._latency_s < 0.0:
            raise DeviceValueError("command_latency_s", f"must be >= 0, got {command_latency_s}")
        x0 = require_finite("insertion_mm", insertion_mm)
        if not lim.insertion_min_mm <= x0 <= lim.insertion_max_mm:
            raise DeviceValueError("insertion_mm", f"{x0} mm is outside the travel "
                                   f"[{lim.insertion_min_mm}, {lim.insertion_max_mm}] mm")
        self._ins = _Axis("insertion", "mm", lim.max_insertion_mm_s, lim.insertion_accel_mm_s2,
                          lim.insertion_min_mm, lim.insertion_max_mm, x0)
        self._rot = _Axis("rotation", "deg", lim.max_rotation_deg_s, lim.rotation_accel_deg_s2,
                          lim.rotation_min_deg, lim.rotation_max_deg,
                          require_finite("rotation_deg", rotation_deg))
        self._encoder = encoder
        self._pending: list[tuple[float, float, float]] = []  # (t_apply_s, mm/s, deg/s)
        self._stopped = False
        self._fault: str | None = None
        self.name = name

    @property
    def limits(self) -> RobotLimits:
        return self._limits

    @property
    def clock_s(self) -> float:
        return self._clock_s

    def command_velocity(self, insertion_mm_s: float, rotation_deg_s: float) -> VelocityCommand:
        """Request velocities (mm/s, deg/s). Speeds beyond the limits are clamped and motion
        further into a travel limit is refused; the returned command carries the reasons.
        Raises DeviceValueError for NaN/inf and DeviceStateError while a fault is latched."""
        ins = require_finite("insertion_mm_s", insertion_mm_s)
        rot = require_finite("rotation_deg_s", rotation_deg_s)
        if self._fault is not None:
            raise DeviceStateError(f"robot fault latched ({self._fault}): call reset() first")
        ins, ins_reasons = self._ins.request(ins)
        rot, rot_reasons = self._rot.request(rot)
        self._stopped = False
        if self._latency_s == 0.0:
            self._ins.apply(ins)
            self._rot.apply(rot)
        else:
            self._pending.append((self._clock_s + self._latency_s, ins, rot))
        reasons = ins_reasons + rot_reasons
        return VelocityCommand(ins, rot, "; ".join(reasons) if reasons else None)

    def stop(self) -> None:
        """Decelerate both axes to zero at the acceleration limits (immediately, no latency)."""
        self._pending.clear()
        self._ins.apply(0.0)
        self._rot.apply(0.0)
        self._stopped = True

    def emergency_stop(self, message: str = "emergency stop") -> None:
        """Stop both axes at once (no ramp) and latch state "fault" until `reset()`."""
        self._pending.clear()
        for axis in (self._ins, self._rot):
            axis.v = axis.target = 0.0
        self._fault = message

    inject_fault = emergency_stop  # e.g. a Dynamixel hardware error (overload, overheating)

    def reset(self) -> None:
        """Clear a latched fault; the robot is then idle at its present position."""
        self._fault = None
        self._stopped = False

    def advance(self, dt_s: float) -> RobotTelemetry:
        """Move the simulation clock on by dt_s (s) and return the telemetry at the new time."""
        dt_s = require_finite("dt_s", dt_s)
        if dt_s < 0.0:
            raise DeviceValueError("dt_s", f"must be >= 0, got {dt_s}")
        end_s = self._clock_s + dt_s
        while self._pending and self._pending[0][0] <= end_s:
            t_apply, ins, rot = self._pending.pop(0)
            self._integrate(max(t_apply - self._clock_s, 0.0))
            self._clock_s = max(t_apply, self._clock_s)
            self._ins.apply(self._ins.request(ins)[0])
            self._rot.apply(self._rot.request(rot)[0])
        self._integrate(end_s - self._clock_s)
        self._clock_s = end_s
        return self.telemetry()

    def _integrate(self, dt_s: float) -> None:
        if dt_s > 0.0 and self._fault is None:
            self._ins.integrate(dt_s)
            self._rot.integrate(dt_s)

    def _state(self) -> tuple[RobotState, str]:
        if self._fault is not None:
            return "fault", f"{self._fault}: call reset() to re-enable"
        pinned = [axis.limit_message() for axis in (self._ins, self._rot) if axis.pinned]
        if pinned:
            return "limit", "; ".join(pinned)
        axes = (self._ins, self._rot)
        if self._pending or any(axis.v != 0.0 or axis.target != 0.0 for axis in axes):
            return "moving", ""
        return ("stopped", "") if self._stopped else ("idle", "")

    def telemetry(self) -> RobotTelemetry:
        """Positions (mm, deg) and measured velocities (mm/s, deg/s) at the present clock."""
        enc = self._encoder
        state, message = self._state()
        return RobotTelemetry(
            t_s=self._clock_s,
            insertion_mm=_quantise(self._ins.x, enc.insertion_mm_per_tick if enc else None),
            rotation_deg=_quantise(self._rot.x, enc.rotation_deg_per_tick if enc else None),
            insertion_mm_s=_quantise(self._ins.v, enc.insertion_mm_s_per_unit if enc else None),
            rotation_deg_s=_quantise(self._rot.v, enc.rotation_deg_s_per_unit if enc else None),
            state=state,
            message=message,
        )

    def status(self) -> DeviceStatus:
        state, message = self._state()
        return DeviceStatus(self.name, "simulated", state != "fault", message or state)

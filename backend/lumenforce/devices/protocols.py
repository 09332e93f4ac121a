"""Device interfaces: the robot, the force/torque sensor and the camera, plus their value types.

Real drivers and the simulated twins implement the same `typing.Protocol`s, so the pipeline and
the service never know which one they talk to. Units: mm, deg, s, N, N*mm; images are (H, W) uint8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from lumenforce.errors import FieldError, LumenForceError

RobotState = Literal["idle", "moving", "stopped", "fault", "limit"]
DeviceKind = Literal["simulated", "real", "disabled"]


class DeviceError(LumenForceError):
    """Base of all device failures (driver, simulator or configuration)."""


class DeviceValueError(DeviceError, FieldError):
    """A command or configuration value that is not acceptable; `field` names it."""


class DeviceStateError(DeviceError, RuntimeError):
    """An operation the device cannot perform in its present state (fault, clock going back)."""


def require_finite(field: str, value: float) -> float:
    """`value` as float, or DeviceValueError naming `field` if it is NaN, inf or not a number."""
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise DeviceValueError(field, f"must be a number, got {value!r}") from exc
    if not math.isfinite(number):
        raise DeviceValueError(field, f"must be finite, got {number}")
    return number


@dataclass(frozen=True)
class DeviceStatus:
    """Health of one device as shown in /api/health: `kind` says whether it is simulated."""

    name: str
    kind: DeviceKind
    ok: bool
    message: str = ""


@dataclass(frozen=True)
class RobotLimits:
    """Speed, acceleration and travel limits of the 2-DOF robot.

    Speeds in mm/s and deg/s, accelerations in mm/s^2 and deg/s^2, travel in mm and deg.
    A rotation bound of None means the rotation axis is unlimited (continuous multi-turn).
    Defaults: XH430-W210 velocity limit 48 rpm = 288 deg/s leaves margin over 180 deg/s; 20 mm/s
    insertion is 38 rpm on a 10 mm roller.
    """

    max_insertion_mm_s: float = 20.0
    max_rotation_deg_s: float = 180.0
    insertion_min_mm: float = 0.0
    insertion_max_mm: float = 500.0
    rotation_min_deg: float | None = None
    rotation_max_deg: float | None = None
    insertion_accel_mm_s2: float = 50.0
    rotation_accel_deg_s2: float = 720.0

    def __post_init__(self) -> None:
        for name in ("max_insertion_mm_s", "max_rotation_deg_s",
                     "insertion_accel_mm_s2", "rotation_accel_deg_s2"):
            if require_finite(name, getattr(self, name)) <= 0.0:
                raise DeviceValueError(name, f"must be > 0, got {getattr(self, name)}")
        lo = require_finite("insertion_min_mm", self.insertion_min_mm)
        hi = require_finite("insertion_max_mm", self.insertion_max_mm)
        if lo >= hi:
            raise DeviceValueError("insertion_max_mm", f"must exceed insertion_min_mm={lo}")
        for name in ("rotation_min_deg", "rotation_max_deg"):
            if getattr(self, name) is not None:
                require_finite(name, getattr(self, name))
        if (self.rotation_min_deg is not None and self.rotation_max_deg is not None
                and self.rotation_min_deg >= self.rotation_max_deg):
            raise DeviceValueError(
                "rotation_max_deg", f"must exceed rotation_min_deg={self.rotation_min_deg}")


def clamp_axis(name: str, unit: str, value: float, max_speed: float, position: float,
               lo: float | None, hi: float | None) -> tuple[float, list[str]]:
    """The one limit policy of an axis, for the simulated and the real robot alike: a speed
    beyond max_speed is clamped to it, and motion further into a travel bound (lo, hi; None:
    unbounded) the axis stands at is refused. Returns the accepted velocity and the reasons."""
    reasons: list[str] = []
    if abs(value) > max_speed:
        value = math.copysign(max_speed, value)
        reasons.append(f"{name} speed limited to {max_speed:g} {unit}/s")
    if value > 0.0 and hi is not None and position >= hi:
        reasons.append(f"{name} at travel max {hi:g} {unit}: only motion towards min allowed")
        value = 0.0
    elif value < 0.0 and lo is not None and position <= lo:
        reasons.append(f"{name} at travel min {lo:g} {unit}: only motion towards max allowed")
        value = 0.0
    return value, reasons


@dataclass(frozen=True)
class VelocityCommand:
    """The velocity the robot accepted (mm/s, deg/s); `reason` says why it differs from the
    request (speed clamp, travel limit) and is None when the request was applied unchanged."""

    insertion_mm_s: float
    rotation_deg_s: float
    reason: str | None = None

    @property
    def clamped(self) -> bool:
        return self.reason is not None


@dataclass(frozen=True)
class RobotTelemetry:
    """One robot reading at time t_s (s): positions (mm, deg), measured velocities (mm/s, deg/s),
    the state and a human-readable message (empty when there is nothing to say)."""

    t_s: float
    insertion_mm: float
    rotation_deg: float
    insertion_mm_s: float
    rotation_deg_s: float
    state: RobotState
    message: str = ""


@dataclass(frozen=True)
class FTSample:
    """One force/torque sample at t_s (s): forces in N, torques in N*mm, sensor frame."""

    t_s: float
    fx_N: float
    fy_N: float
    fz_N: float
    tx_Nmm: float
    ty_Nmm: float
    tz_Nmm: float

    def as_tuple(self) -> tuple[float, float, float, float, float, float]:
        """(fx, fy, fz, tx, ty, tz) in N and N*mm."""
        return (self.fx_N, self.fy_N, self.fz_N, self.tx_Nmm, self.ty_Nmm, self.tz_Nmm)


@dataclass(frozen=True, eq=False)
class Frame:
    """One camera frame: running index (0 = first frame), exposure time t_s (s), image (H, W)
    uint8 (read-only); source_frame: its number at the source where that differs from the
    running index (a video file's frame number, which restarts when the file loops)."""

    index: int
    t_s: float
    image: np.ndarray = field(repr=False)
    source_frame: int | None = None


@runtime_checkable
class Robot(Protocol):
    """The 2-DOF guidewire robot (insertion roller + rotation), driven in velocity mode."""

    @property
    def limits(self) -> RobotLimits: ...

    def command_velocity(self, insertion_mm_s: float, rotation_deg_s: float) -> VelocityCommand:
        """Request velocities (mm/s, deg/s); returns what was applied after clamping."""
        ...

    def stop(self) -> None:
        """Decelerate both axes to zero at the acceleration limits."""
        ...

    def emergency_stop(self, message: str = "emergency stop") -> None:
        """Stop at once and latch: every command is refused until reset()."""
        ...

    def reset(self) -> None:
        """Release a latched emergency stop (not a hardware fault)."""
        ...

    def telemetry(self) -> RobotTelemetry: ...

    def status(self) -> DeviceStatus: ...


@runtime_checkable
class ForceSensor(Protocol):
    """A 6-axis force/torque sensor sampled at a fixed rate."""

    @property
    def rate_hz(self) -> float: ...

    def read(self) -> list[FTSample]:
        """All samples acquired since the previous read, oldest first."""
        ...

    def tare(self) -> None:
        """Zero the sensor: subtract the present offset so unloaded readings centre on zero."""
        ...

    def status(self) -> DeviceStatus: ...


@runtime_checkable
class Camera(Protocol):
    """A frame source at a fixed rate."""

    @property
    def fps(self) -> float: ...

    @property
    def size_px(self) -> tuple[int, int]:
        """(height, width) in px."""
        ...

    def grab(self) -> Frame | None:
        """The newest frame not yet grabbed (older ones are dropped), or None."""
        ...

    def wait_frame(self, timeout_s: float) -> bool:
        """Block until a frame not yet grabbed is waiting (True) or timeout_s passed (False)."""
        ...

    def captured_unix_s(self, frame: Frame) -> float:
        """Wall time (s since the epoch) a grabbed frame was taken: the age of what is shown."""
        ...

    def status(self) -> DeviceStatus: ...

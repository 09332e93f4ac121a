"""The digital twin's robot, camera and F/T sensor: the device Protocols over the simulated
devices, thread safe, driven by the twin (sim/twin.py) through their public methods only.

TwinRobot refuses the direction of motion the simulator blocked (a dead end, like a servo
stalling against the wire) and says so in its telemetry and status. TwinCamera hands out copies
of the frame buffer the twin rendered last, at their exposure times, and tells when each became
available. TwinForceSensor samples the wire's resultant on the phantom. Camera and sensor report
the twin's worker being down (the `down` callback) as not ok; grab() then raises.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .protocols import (
    DeviceError,
    DeviceStateError,
    DeviceStatus,
    Frame,
    FTSample,
    RobotLimits,
    RobotTelemetry,
    VelocityCommand,
)
from .sim_camera import SimulatedCamera
from .sim_ft import SimulatedForceSensor
from .sim_robot import SimulatedRobot

DownFn = Callable[[], "str | None"]
"""Why the twin cannot make frames or samples now (its worker restarting or failed), or None."""

AVAILABLE_KEPT = 64  # availability times kept for this many recent frames


class TwinWorkerError(DeviceError):
    """The digital twin's worker process could not start, died or stopped answering."""


@dataclass(frozen=True)
class Block:
    """A motion the simulator refused: from (insertion_mm, rotation_deg), insertion and
    rotation directions (+1/-1/0) of the failed step, and the simulator's message."""

    insertion_mm: float
    rotation_deg: float
    insertion_sign: int
    rotation_sign: int
    message: str
    since_unix_s: float


def sign(x: float, eps: float = 1e-9) -> int:
    return 1 if x > eps else (-1 if x < -eps else 0)


class TwinRobot:
    """The twin's robot (implements Robot): a SimulatedRobot behind a lock, which refuses the
    direction of motion the simulator blocked and reports the block in its telemetry."""

    def __init__(self, robot: SimulatedRobot) -> None:
        self._robot = robot
        self._lock = threading.RLock()
        self._block: Block | None = None
        self.name = robot.name

    # -- Robot Protocol -----------------------------------------------------------------------
    @property
    def limits(self) -> RobotLimits:
        return self._robot.limits

    def command_velocity(self, insertion_mm_s: float, rotation_deg_s: float) -> VelocityCommand:
        """Velocities (mm/s, deg/s), clamped by the limits; a direction the simulator blocked
        (a dead end) is refused with the reason."""
        with self._lock:
            cmd = self._robot.command_velocity(insertion_mm_s, rotation_deg_s)
            block = self._block
            if block is None:
                return cmd
            ins, rot, reasons = cmd.insertion_mm_s, cmd.rotation_deg_s, [cmd.reason]
            if block.insertion_sign and sign(ins) == block.insertion_sign:
                ins, reasons = 0.0, [*reasons, f"insertion refused: {block.message}"]
            if block.rotation_sign and sign(rot) == block.rotation_sign:
                rot, reasons = 0.0, [*reasons, f"rotation refused: {block.message}"]
            if (ins, rot) != (cmd.insertion_mm_s, cmd.rotation_deg_s):
                self._robot.command_velocity(ins, rot)
            reason = "; ".join(r for r in reasons if r) or None
            return VelocityCommand(ins, rot, reason)

    def stop(self) -> None:
        with self._lock:
            self._robot.stop()

    def emergency_stop(self, message: str = "emergency stop") -> None:
        with self._lock:
            self._robot.emergency_stop(message)

    def reset(self) -> None:
        with self._lock:
            self._robot.reset()

    def telemetry(self) -> RobotTelemetry:
        with self._lock:
            tel = self._robot.telemetry()
            block = self._block
        if block is None or tel.state == "fault":
            return tel
        message = f"{block.message}" + (f"; {tel.message}" if tel.message else "")
        state = "limit" if tel.state in ("idle", "stopped", "limit") else tel.state
        return RobotTelemetry(tel.t_s, tel.insertion_mm, tel.rotation_deg, tel.insertion_mm_s,
                              tel.rotation_deg_s, state, message)

    def status(self) -> DeviceStatus:
        with self._lock:
            status = self._robot.status()
            block = self._block
        if block is not None and status.ok:
            return DeviceStatus(status.name, "simulated", True, block.message)
        return status

    # -- what the twin drives -------------------------------------------------------------------
    def advance_to(self, t_s: float) -> RobotTelemetry:
        """Move the simulated axes on to twin time t_s (s); the telemetry then."""
        with self._lock:
            return self._robot.advance(max(0.0, t_s - self._robot.clock_s))

    @property
    def block(self) -> Block | None:
        return self._block

    def set_block(self, block: Block | None) -> None:
        """Refuse (or, None, allow again) the motion of `block`."""
        with self._lock:
            self._block = block

    def stall(self, message: str) -> None:
        """Both axes stop at once, as servos stall against a blocked wire (no latch)."""
        with self._lock:
            if self._robot.status().ok:
                self._robot.emergency_stop(message)
                self._robot.reset()

    def fault(self, message: str) -> None:
        """Latch an emergency stop with `message` (the twin failed), unless one is latched."""
        with self._lock:
            if self._robot.status().ok:
                self._robot.emergency_stop(message)


class TwinCamera:
    """The twin's camera (implements Camera): newest-wins frames, copied out of the buffer the
    twin delivered last. wait_frame(timeout_s) blocks until a frame is waiting;
    captured_unix_s(frame) is when the frame became available (the end of its readout)."""

    def __init__(self, fps: float, size_px: tuple[int, int], down: DownFn, *,
                 start_unix_s: float) -> None:
        self._camera = SimulatedCamera(self._buffer_now, fps, size_px,
                                       start_unix_s=start_unix_s)
        self._down = down
        self._lock = threading.Lock()  # the buffer handed out, and the copy out of it
        self._buffer: np.ndarray | None = None
        self._available_unix: dict[int, float] = {}
        self.name = self._camera.name

    @property
    def fps(self) -> float:
        return self._camera.fps

    @property
    def size_px(self) -> tuple[int, int]:
        return self._camera.size_px

    @property
    def dropped_frames(self) -> int:
        return self._camera.dropped_frames

    @property
    def now_s(self) -> float:
        return self._camera.now_s

    def grab(self) -> Frame | None:
        """The newest frame (a copy), or None; TwinWorkerError while the twin's worker is down
        or failed, DeviceStateError when the twin is closed."""
        with self._lock:
            down = self._down()
            if down is not None:
                raise TwinWorkerError(down)
            if self._buffer is None:
                raise DeviceStateError("the digital twin is closed (start() opens it again)")
            return self._camera.grab()

    def wait_frame(self, timeout_s: float) -> bool:
        """True as soon as a frame is waiting, False after timeout_s (s)."""
        return self._camera.wait_frame(timeout_s)

    def captured_unix_s(self, frame: Frame) -> float:
        return self._available_unix.get(frame.index, self._camera.captured_unix_s(frame))

    def status(self) -> DeviceStatus:
        down = self._down()
        if down is not None:
            return DeviceStatus(self.name, "simulated", False, down)
        return self._camera.status()

    # -- what the twin drives -------------------------------------------------------------------
    def _buffer_now(self, _t_s: float) -> np.ndarray:
        """SimulatedCamera's render callback (in grab(), under _lock): the delivered buffer."""
        assert self._buffer is not None  # grab() checked it under the same lock
        return self._buffer

    def attach(self, buffer: np.ndarray | None) -> None:
        """The buffer frames are copied from (None: the twin is closed; no copy is under way
        once this returns)."""
        with self._lock:
            self._buffer = buffer

    def deliver(self, buffer: np.ndarray, t_s: float, available_unix_s: float) -> None:
        """The frames due up to twin time t_s (s) are ready, the newest drawn in `buffer`,
        which the twin leaves alone until the next delivery; it became available at
        available_unix_s (unix s). Wakes wait_frame."""
        with self._lock:
            self._buffer = buffer
            self._camera.advance_to(max(t_s, self._camera.now_s))
            newest = self._camera.frames_due - 1
            self._available_unix[newest] = available_unix_s
            for old in [k for k in self._available_unix if k < newest - AVAILABLE_KEPT]:
                del self._available_unix[old]


class TwinForceSensor:
    """The twin's F/T sensor (implements ForceSensor): a SimulatedForceSensor behind a lock."""

    def __init__(self, sensor: SimulatedForceSensor, down: DownFn) -> None:
        self._sensor = sensor
        self._down = down
        self._lock = threading.Lock()
        self.name = sensor.name

    @property
    def rate_hz(self) -> float:
        return self._sensor.rate_hz

    def read(self) -> list[FTSample]:
        with self._lock:
            return self._sensor.read()

    def tare(self) -> None:
        with self._lock:
            self._sensor.tare()

    def status(self) -> DeviceStatus:
        down = self._down()
        if down is not None:
            return DeviceStatus(self.name, "simulated", False, down)
        with self._lock:
            return self._sensor.status()

    def advance_to(self, t_s: float) -> None:
        """Sample on to twin time t_s (s)."""
        with self._lock:
            if t_s > self._sensor.now_s:
                self._sensor.advance_to(t_s)

"""The real-time digital twin: simulated robot -> guidewire physics -> camera frames and F/T.

A thread runs the twin on the wall clock: at every F/T sample time it advances the robot and
feeds the sensor the wire's resultant on the phantom; at every camera frame time it also steps
the simulator towards the robot's insertion and rotation (at most MAX_SUBSTEPS_PER_TICK steps
of <= 0.5 mm per frame, so the frame cadence holds; the simulator catches up on the next
frames) and renders the frame that became due (off the consumer's thread, like a camera's
readout).

A SimulationError (a dead end, no equilibrium) never reaches the thread's caller: the robot is
stopped at once (as a servo stalls against the blocked wire), the motion in the failing
direction is refused (like a travel limit) and the message shows in the robot's telemetry and
status until the wire is retracted or turned. The wire state is never replaced by a non-finite
one. `.robot`, `.camera` and `.ft_sensor` implement the device Protocols and are thread safe.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..analysis.config import (
    BaseConfig,
    CalibrationConfig,
    GuidewireConfig,
    TrialConfig,
)
from ..core.profiles import get_profile
from ..devices.protocols import (
    DeviceStatus,
    Frame,
    FTSample,
    Robot,
    RobotLimits,
    RobotTelemetry,
    VelocityCommand,
)
from ..devices.sim_camera import SimulatedCamera
from ..devices.sim_ft import SimulatedForceSensor
from ..devices.sim_robot import SimulatedRobot
from ..sim.camera_view import PhantomCamera
from ..sim.navigation import GuidewireSimulator, NavigationSettings, SimulationError, WireState
from ..sim.phantom import wall_polylines_mm
from ..sim.phantom_library import get_phantom
from ..sim.trial import BASE_OFFSET_MM
from .config import RigConfig

MAX_SUBSTEPS_PER_TICK = 4  # simulator steps (<= 0.5 mm each) per tick; the rest next tick
PHANTOM_FRAME_MM = (216.0, 384.0)  # (height, width) of the library phantoms' frame
ROTATION_RETRY_DEG = 2.0  # turning this far from a blocked pose lets the blocked push retry
UNBLOCK_MM = 0.25  # moving the wire this far from a blocked pose clears the block
_SUBSTEP_DEG = 10.0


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


def _sign(x: float, eps: float = 1e-9) -> int:
    return 1 if x > eps else (-1 if x < -eps else 0)


class TwinRobot:
    """The twin's robot (implements Robot): a SimulatedRobot behind a lock, which refuses the
    direction of motion the simulator blocked and reports the block in its telemetry."""

    def __init__(self, robot: SimulatedRobot, twin: DigitalTwin) -> None:
        self._robot = robot
        self._twin = twin
        self.name = robot.name

    @property
    def limits(self) -> RobotLimits:
        return self._robot.limits

    def command_velocity(self, insertion_mm_s: float, rotation_deg_s: float) -> VelocityCommand:
        """Velocities (mm/s, deg/s), clamped by the limits; a direction the simulator blocked
        (a dead end) is refused with the reason."""
        with self._twin._lock:
            cmd = self._robot.command_velocity(insertion_mm_s, rotation_deg_s)
            block = self._twin._block
            if block is None:
                return cmd
            ins, rot, reasons = cmd.insertion_mm_s, cmd.rotation_deg_s, [cmd.reason]
            if block.insertion_sign and _sign(ins) == block.insertion_sign:
                ins, reasons = 0.0, [*reasons, f"insertion refused: {block.message}"]
            if block.rotation_sign and _sign(rot) == block.rotation_sign:
                rot, reasons = 0.0, [*reasons, f"rotation refused: {block.message}"]
            if (ins, rot) != (cmd.insertion_mm_s, cmd.rotation_deg_s):
                self._robot.command_velocity(ins, rot)
            reason = "; ".join(r for r in reasons if r) or None
            return VelocityCommand(ins, rot, reason)

    def stop(self) -> None:
        with self._twin._lock:
            self._robot.stop()

    def emergency_stop(self, message: str = "emergency stop") -> None:
        with self._twin._lock:
            self._robot.emergency_stop(message)

    def reset(self) -> None:
        with self._twin._lock:
            self._robot.reset()

    def telemetry(self) -> RobotTelemetry:
        with self._twin._lock:
            tel = self._robot.telemetry()
            block = self._twin._block
        if block is None or tel.state == "fault":
            return tel
        message = f"{block.message}" + (f"; {tel.message}" if tel.message else "")
        state = "limit" if tel.state in ("idle", "stopped", "limit") else tel.state
        return RobotTelemetry(tel.t_s, tel.insertion_mm, tel.rotation_deg, tel.insertion_mm_s,
                              tel.rotation_deg_s, state, message)

    def status(self) -> DeviceStatus:
        with self._twin._lock:
            status = self._robot.status()
            block = self._twin._block
        if block is not None and status.ok:
            return DeviceStatus(status.name, "simulated", True, block.message)
        return status


class TwinForceSensor:
    """The twin's F/T sensor (implements ForceSensor): a SimulatedForceSensor behind a lock."""

    def __init__(self, sensor: SimulatedForceSensor, twin: DigitalTwin) -> None:
        self._sensor = sensor
        self._twin = twin
        self.name = sensor.name

    @property
    def rate_hz(self) -> float:
        return self._sensor.rate_hz

    def read(self) -> list[FTSample]:
        with self._twin._ft_lock:
            return self._sensor.read()

    def tare(self) -> None:
        with self._twin._ft_lock:
            self._sensor.tare()

    def status(self) -> DeviceStatus:
        with self._twin._ft_lock:
            return self._sensor.status()


class TwinCamera:
    """The twin's camera (implements Camera): newest-wins frames rendered by the twin thread
    at their exposure time. wait_frame(timeout_s) blocks until a frame is waiting;
    captured_unix_s(frame) is when the frame became available (the end of its readout)."""

    def __init__(self, camera: SimulatedCamera, twin: DigitalTwin) -> None:
        self._camera = camera
        self._twin = twin
        self.name = camera.name

    @property
    def fps(self) -> float:
        return self._camera.fps

    @property
    def size_px(self) -> tuple[int, int]:
        return self._camera.size_px

    @property
    def dropped_frames(self) -> int:
        return self._camera.dropped_frames

    def grab(self) -> Frame | None:
        with self._twin._frame_ready:
            frame = self._camera.grab()
            if frame is not None:
                self._twin._camera_grabbed = frame.index + 1
            return frame

    def wait_frame(self, timeout_s: float) -> bool:
        """True as soon as a frame is waiting, False after timeout_s (s)."""
        twin = self._twin
        with twin._frame_ready:
            return twin._frame_ready.wait_for(
                lambda: twin._camera_due > twin._camera_grabbed, timeout_s)

    def captured_unix_s(self, frame: Frame) -> float:
        return self._twin._available_unix.get(frame.index, self._twin.unix_time(frame.t_s))

    def status(self) -> DeviceStatus:
        with self._twin._frame_ready:
            return self._camera.status()


class DigitalTwin:
    """The simulated rig of a RigConfig: phantom, wire, robot, camera and F/T sensor on the
    wall clock. insertion_mm: start with that much wire already inserted (the simulator walks
    there in the constructor, ~12 ms per mm). `start()` runs the thread, `close()` stops it."""

    def __init__(self, config: RigConfig, *, insertion_mm: float = 0.0) -> None:
        sim_cfg = config.simulation
        self.config = config
        self.phantom = get_phantom(sim_cfg.phantom)
        self.material = get_profile(sim_cfg.profile).case_fields()
        self.sim = GuidewireSimulator(self.phantom, self.material,
                                      NavigationSettings(mu=sim_cfg.mu))
        self.mm_per_px = float(sim_cfg.mm_per_px)
        size = (config.camera.height or round(PHANTOM_FRAME_MM[0] / self.mm_per_px),
                config.camera.width or round(PHANTOM_FRAME_MM[1] / self.mm_per_px))
        self.view = PhantomCamera(self.phantom, self.mm_per_px, size_px=size)
        self._rng = np.random.default_rng(sim_cfg.seed)
        self._roadmap_rng = np.random.default_rng(sim_cfg.seed + 1)
        access = np.asarray(self.phantom.access_point_mm, float)
        direction = np.asarray(self.phantom.access_direction, float)
        self.base_mm = access + BASE_OFFSET_MM * direction
        edge_mm = 2.0 * (size[0] + size[1]) * self.mm_per_px  # the sheath to the image edge
        self._proximal = access[None, :] - direction[None, :] * np.linspace(edge_mm, 0, 50)[:, None]
        rob = config.robot
        limits = RobotLimits(max_insertion_mm_s=rob.max_insertion_mm_s,
                             max_rotation_deg_s=rob.max_rotation_deg_s,
                             insertion_max_mm=rob.insertion_max_mm)
        if insertion_mm > 0:
            self.sim.step(float(insertion_mm), 0.0)
        self._lock = threading.RLock()  # robot + simulator state + block
        self._ft_lock = threading.Lock()
        self._frame_ready = threading.Condition(threading.Lock())  # camera bookkeeping
        self._render_lock = threading.Lock()  # PhantomCamera's buffers
        self._block: Block | None = None
        self._wire_mm = self._wire_polyline(self.sim.state)
        self._resultant = np.zeros(6)
        self._rendered: tuple[float, np.ndarray] | None = None
        self._available_unix: dict[int, float] = {}
        self._camera_due = 0  # frames due so far
        self._camera_grabbed = 0  # frames grabbed or dropped so far
        self._sim_robot = SimulatedRobot(limits, insertion_mm=self.sim.state.insertion_mm)
        self._camera_sim = SimulatedCamera(self._render_at, config.camera.fps, size)
        self._sensor_sim = SimulatedForceSensor(lambda t: tuple(self._resultant),
                                                rate_hz=config.ft_sensor.rate_hz,
                                                seed=sim_cfg.seed)
        self.robot = TwinRobot(self._sim_robot, self)
        self.camera = TwinCamera(self._camera_sim, self)
        self.ft_sensor = TwinForceSensor(self._sensor_sim, self)
        self._external: Robot | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._t0_mono = time.monotonic()
        self._t0_unix = time.time()
        self.ticks = 0
        self.tick_errors = 0
        self.last_error = ""
        self.step_seconds = 0.0  # time of the last tick's simulator steps

    # --- clock ------------------------------------------------------------------------------
    def now_s(self) -> float:
        """Twin time (s): the wall clock since construction; every device's t_s uses it."""
        return time.monotonic() - self._t0_mono

    def unix_time(self, t_s: float) -> float:
        """Unix time (s) of twin time t_s."""
        return self._t0_unix + t_s

    # --- static views -----------------------------------------------------------------------
    def roadmap(self) -> np.ndarray:
        """The empty vessel image (H, W) uint8, as the camera sees it (with sensor noise)."""
        with self._render_lock:
            return self.view.roadmap(self._roadmap_rng)

    def base_px(self) -> tuple[float, float]:
        """Pixel [x, y] where the analysis window starts (BASE_OFFSET_MM past the access)."""
        px = self.view.mm_to_px(self.base_mm[None, :])[0]
        return float(px[0]), float(px[1])

    def trial_config(self) -> TrialConfig:
        """The analysis settings that fit the twin: scale calibration, the base point and the
        simulated wire, with the rig's [calibration]/[base]/[guidewire]/[segmentation]/[model]
        sections where the rig config gives them."""
        cfg = self.config
        base = self.base_px()
        return TrialConfig(
            calibration=cfg.calibration or CalibrationConfig(mm_per_px=self.mm_per_px),
            base=cfg.base or BaseConfig(point_px=[base[0], base[1]]),
            guidewire=cfg.guidewire or GuidewireConfig(profile=cfg.simulation.profile),
            segmentation=cfg.segmentation, model=cfg.model)

    def wall_polylines_mm(self) -> list[np.ndarray]:
        """The vessel walls as polylines (each (n, 2) mm, image frame)."""
        return [np.asarray(p, float) for p in wall_polylines_mm(self.phantom)]

    def wire_mm(self) -> np.ndarray:
        """The wire as drawn: (n, 2) mm from the image edge (sheath) to the tip."""
        return self._wire_mm

    def resultant(self) -> np.ndarray:
        """(fx, fy, fz, tx, ty, tz) true wire-on-phantom load now (N, N*mm)."""
        return self._resultant.copy()

    def block(self) -> Block | None:
        """The motion the simulator refuses now (a dead end), or None."""
        return self._block

    # --- threads ----------------------------------------------------------------------------
    def follow(self, robot: Robot | None) -> None:
        """Drive the twin's wire from an external robot's telemetry (mixed rigs: a real robot
        with the simulated camera); None: back to the twin's own robot."""
        with self._lock:
            self._external = robot

    def start(self) -> None:
        """Start the real-time thread (idempotent)."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="lumenforce-twin", daemon=True)
        self._thread.start()

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread and the robot."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._thread = None
        with self._lock:
            self._sim_robot.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        fps, ft_rate = self._camera_sim.fps, self._sensor_sim.rate_hz
        while not self._stop.is_set():
            now = self.now_s()
            next_frame = (math.floor(now * fps + 1e-9) + 1) / fps
            next_ft = (math.floor(now * ft_rate + 1e-9) + 1) / ft_rate
            wait = min(next_frame, next_ft) - self.now_s()
            if wait > 0 and self._stop.wait(wait):
                break
            try:
                self.tick(self.now_s())
            except Exception as exc:  # a bug must not kill the twin: report, go on
                self.tick_errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                self._stop.wait(0.05)

    def tick(self, t_s: float) -> None:
        """Advance everything to twin time t_s (s): robot, simulator, sensor, camera."""
        with self._lock:
            robot_tel = self._sim_robot.advance(max(0.0, t_s - self._sim_robot.clock_s))
            external = self._external
        fps = self._camera_sim.fps
        due = math.floor(t_s * fps + 1e-9)
        if due > self._camera_due:  # the wire moves once per frame, just before its exposure
            tel = robot_tel if external is None else external.telemetry()
            t0 = time.perf_counter()
            self._step_towards(tel.insertion_mm, tel.rotation_deg, external)
            self.step_seconds = time.perf_counter() - t0
        with self._ft_lock:
            if t_s > self._sensor_sim.now_s:
                self._sensor_sim.advance_to(t_s)
        if due > self._camera_due:
            frame_t = self._camera_sim.frame_time_s(due - 1)
            with self._render_lock:
                image = self.view.frame(self._wire_mm, self._rng)
            self._rendered = (frame_t, image)
            with self._frame_ready:
                self._camera_sim.advance_to(max(t_s, self._camera_sim.now_s))
                self._camera_due = due
                self._available_unix[due - 1] = time.time()
                for old in [k for k in self._available_unix if k < due - 64]:
                    del self._available_unix[old]
                self._frame_ready.notify_all()
        self.ticks += 1

    def _render_at(self, t_s: float) -> np.ndarray:
        """SimulatedCamera's render callback: the frame the twin thread rendered for t_s, or
        (if the thread has moved on) a fresh render of the present wire."""
        rendered = self._rendered
        if rendered is not None and abs(rendered[0] - t_s) < 1e-9:
            return rendered[1]
        with self._render_lock:
            return self.view.frame(self._wire_mm, self._rng)

    # --- physics ----------------------------------------------------------------------------
    def _wire_polyline(self, state: WireState) -> np.ndarray:
        shape = self.sim.shape_world(state)
        if len(shape) < 2:
            return self._proximal.copy()
        return np.vstack([self._proximal, shape[1:, 1:3]])

    def _step_towards(self, insertion_mm: float, rotation_deg: float,
                      external: Robot | None) -> None:
        """Up to MAX_SUBSTEPS_PER_TICK simulator steps towards the robot's pose, honouring
        (and clearing) a block."""
        state = self.sim.state
        target_ins, target_rot = float(insertion_mm), float(rotation_deg)
        if not (math.isfinite(target_ins) and math.isfinite(target_rot)):
            return
        target_ins = max(target_ins, 0.0)
        block = self._block
        if block is not None and (
                abs(state.insertion_mm - block.insertion_mm) >= UNBLOCK_MM
                or abs(state.rotation_deg - block.rotation_deg) >= ROTATION_RETRY_DEG):
            with self._lock:  # the wire moved another way (targets are clamped): retry
                self._block = block = None
        if block is not None:
            if block.insertion_sign > 0:
                target_ins = min(target_ins, block.insertion_mm)
            elif block.insertion_sign < 0:
                target_ins = max(target_ins, block.insertion_mm)
            if block.rotation_sign > 0:
                target_rot = min(target_rot, block.rotation_deg)
            elif block.rotation_sign < 0:
                target_rot = max(target_rot, block.rotation_deg)
        for _ in range(MAX_SUBSTEPS_PER_TICK):
            state = self.sim.state
            d_ins = target_ins - state.insertion_mm
            d_rot = target_rot - state.rotation_deg
            if abs(d_ins) < 1e-6 and abs(d_rot) < 1e-6:
                return
            scale = min(1.0, self.sim.settings.substep_mm / max(abs(d_ins), 1e-12),
                        _SUBSTEP_DEG / max(abs(d_rot), 1e-12))
            ins = state.insertion_mm + d_ins * scale
            rot = state.rotation_deg + d_rot * scale
            try:
                new = self.sim.step(ins, rot)
                if not (np.all(np.isfinite(new.xy)) and np.all(np.isfinite(new.point_force_n))):
                    raise SimulationError(f"non-finite wire state at {ins:.2f} mm")
            except SimulationError as exc:
                self.sim.state = state
                self._blocked(state, d_ins, d_rot, str(exc), external)
                return
            wire = self._wire_polyline(new)
            fx, fy, tz = self.sim.resultant_on_phantom(new)
            self._wire_mm = wire
            self._resultant = np.array([fx, fy, 0.0, 0.0, 0.0, tz])

    def _blocked(self, state: WireState, d_ins: float, d_rot: float, message: str,
                 external: Robot | None) -> None:
        """Stop the robot at once and refuse the failing direction."""
        block = Block(state.insertion_mm, state.rotation_deg, _sign(d_ins), _sign(d_rot),
                      message, time.time())
        with self._lock:
            self._block = block
            if external is None and self._sim_robot.status().ok:
                self._sim_robot.emergency_stop(message)  # stall: both axes stop at once
                self._sim_robot.reset()
        if external is not None:
            external.stop()

    def status(self) -> dict[str, Any]:
        """The twin's health: thread alive, ticks, errors, the block message."""
        block = self._block
        return {"running": self.running, "ticks": self.ticks, "tick_errors": self.tick_errors,
                "last_error": self.last_error, "blocked": None if block is None else block.message,
                "insertion_mm": float(self.sim.state.insertion_mm),
                "rotation_deg": float(self.sim.state.rotation_deg),
                "step_ms": 1e3 * self.step_seconds}

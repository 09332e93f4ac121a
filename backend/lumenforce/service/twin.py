"""The real-time digital twin: simulated robot -> guidewire physics -> camera frames and F/T.

A thread runs the twin on the wall clock: at every F/T sample time it advances the robot and
feeds the sensor the wire's resultant on the phantom; at every camera frame time it also steps
the simulator towards the robot's insertion and rotation (at most MAX_SUBSTEPS_PER_TICK steps
of <= 0.5 mm per frame, so the frame cadence holds; the simulator catches up on the next
frames) and renders the frame that became due (off the consumer's thread, like a camera's
readout).

The simulator and the renderer (~15 ms of GIL-holding Python/numpy a 1080p frame) run in a
spawned worker process (`twin_worker.worker_main`), so the service's interpreter only keeps the
books: per frame the twin thread sends the target pose and receives the wire polyline, the
resultant and the simulator's pose; the frame itself is rendered into one of two
shared-memory buffers (the one the camera is not handing out) and copied once when
camera.grab() takes it. A worker that dies or stops answering is reported (status, the robot
emergency-stopped with the reason, camera.grab() raising DeviceError) and restarted at the last
pose, at most MAX_RESTARTS times a minute; then the twin fails clearly. The worker is a daemon,
ends when its pipe closes or its parent is gone, and close() joins it and unlinks the shared
memory. `in_process=True` runs the same engine in the twin thread (quick unit tests).

A SimulationError (a dead end, no equilibrium) never reaches the thread's caller: the robot is
stopped at once (as a servo stalls against the blocked wire), the motion in the failing
direction is refused (like a travel limit) and the message shows in the robot's telemetry and
status until the wire is retracted or turned. The wire state is never replaced by a non-finite
one. `.robot`, `.camera` and `.ft_sensor` implement the device Protocols and are thread safe.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass, replace
from multiprocessing.shared_memory import SharedMemory
from typing import Any

import numpy as np

from ..analysis.config import (
    BaseConfig,
    CalibrationConfig,
    GuidewireConfig,
    TrialConfig,
)
from ..devices.protocols import (
    DeviceError,
    DeviceStateError,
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
from ..sim.phantom_library import get_phantom
from ..sim.truth import TWIN_CONTACT_DISTANCE_PX
from .config import RigConfig
from .twin_worker import (
    SimulatorFactory,
    StepReply,
    TwinEngine,
    frame_size_px,
    slot_views,
    worker_main,
)

ROTATION_RETRY_DEG = 2.0  # turning this far from a blocked pose lets the blocked push retry
UNBLOCK_MM = 0.25  # moving the wire this far from a blocked pose clears the block
FRAME_SLOTS = 2  # shared-memory frame buffers: the one handed out + the one being drawn
SHM_PREFIX = "lumenforce_twin_"  # /dev/shm/<prefix><pid>_<hex>
START_TIMEOUT_S = 60.0  # spawn + imports + walking the wire to its pose
REPLY_TIMEOUT_S = 5.0  # a frame's step + render takes ~15-30 ms
MAX_RESTARTS = 3  # worker restarts allowed within RESTART_WINDOW_S
RESTART_WINDOW_S = 60.0


class TwinWorkerError(DeviceError):
    """The twin's worker process could not start, died or stopped answering."""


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
        down = self._twin.down_message()
        if down is not None:
            return DeviceStatus(self.name, "simulated", False, down)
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
        """The newest frame (a copy), or None; raises TwinWorkerError while the twin's worker
        is down or failed."""
        with self._twin._frame_ready:
            self._twin.raise_if_down()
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
        down = self._twin.down_message()
        if down is not None:
            return DeviceStatus(self.name, "simulated", False, down)
        with self._twin._frame_ready:
            return self._camera.status()


class _LocalLink:
    """The engine in the twin's own thread (in_process=True: quick tests, no worker)."""

    pid: int | None = None
    shm_name: str | None = None

    def __init__(self, config: RigConfig, insertion_mm: float, rotation_deg: float,
                 sim_factory: SimulatorFactory | None, strict: bool) -> None:
        self.engine = TwinEngine(config, insertion_mm, rotation_deg, sim_factory, strict=strict)
        self.frames = [np.zeros(frame_size_px(config), np.uint8) for _ in range(FRAME_SLOTS)]
        self.initial = self.engine.reply(render_s=self.engine.render(self.frames[0]))
        self.base_px = self.engine.base_px()
        self.walls_mm = self.engine.wall_polylines_mm()
        self._lock = threading.Lock()

    @property
    def alive(self) -> bool:
        return bool(self.frames)

    def step(self, insertion_mm: float, rotation_deg: float, slot: int) -> StepReply:
        with self._lock:
            reply = self.engine.advance(insertion_mm, rotation_deg)
            return replace(reply, render_s=self.engine.render(self.frames[slot]))

    def roadmap(self) -> np.ndarray:
        with self._lock:
            return self.engine.roadmap()

    def close(self) -> None:
        self.frames = []


class _ProcessLink:
    """The engine in a spawned daemon worker: a pipe for requests and replies, FRAME_SLOTS
    frame buffers in one shared-memory block (unlinked by close())."""

    def __init__(self, config: RigConfig, insertion_mm: float, rotation_deg: float,
                 sim_factory: SimulatorFactory | None, strict: bool) -> None:
        size = frame_size_px(config)
        self._shm: SharedMemory | None = SharedMemory(
            create=True, size=FRAME_SLOTS * size[0] * size[1],
            name=f"{SHM_PREFIX}{os.getpid()}_{secrets.token_hex(4)}")
        self.shm_name = self._shm.name
        self.frames: list[np.ndarray] = []
        self._lock = threading.Lock()
        self._closed = False
        ctx = multiprocessing.get_context("spawn")  # never fork: the service has threads
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(
            target=worker_main, name="lumenforce-twin-worker", daemon=True,
            args=(child, config, float(insertion_mm), float(rotation_deg), self.shm_name,
                  FRAME_SLOTS, sim_factory, os.getpid(), strict))
        self._started = False
        try:
            self._process.start()
            self._started = True
            child.close()
            answer = self._recv(START_TIMEOUT_S, "start-up")
            if answer[0] != "ready":
                raise TwinWorkerError(f"the digital twin worker could not start: {answer[1]}")
            self.initial: StepReply = answer[1]
            self.base_px: tuple[float, float] = answer[2]
            self.walls_mm: list[np.ndarray] = answer[3]
            self.frames = slot_views(self._shm, size, FRAME_SLOTS)
        except BaseException:
            child.close()
            self.close()
            raise
        self.pid = self._process.pid

    @property
    def alive(self) -> bool:
        return not self._closed and self._process.is_alive()

    def _death(self, what: str) -> str:
        self._process.join(0.5)
        code = self._process.exitcode
        how = ("still running" if code is None else
               f"killed by signal {-code}" if code < 0 else f"exit code {code}")
        return (f"the digital twin worker (pid {self._process.pid}) died during the {what} "
                f"({how})")

    def _recv(self, timeout_s: float, what: str) -> tuple[Any, ...]:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                if self._conn.poll(max(0.0, min(0.05, deadline - time.monotonic()))):
                    answer: tuple[Any, ...] = self._conn.recv()
                    return answer
            except (EOFError, OSError) as exc:
                raise TwinWorkerError(self._death(what)) from exc
            if not self._process.is_alive():
                raise TwinWorkerError(self._death(what))
            if time.monotonic() > deadline:
                raise TwinWorkerError(f"the digital twin worker (pid {self._process.pid}) did "
                                      f"not answer the {what} within {timeout_s:g} s")

    def _request(self, message: tuple[Any, ...], what: str) -> tuple[Any, ...]:
        with self._lock:
            if self._closed:
                raise TwinWorkerError(f"the digital twin worker is closed (the {what})")
            try:
                self._conn.send(message)
            except OSError as exc:
                raise TwinWorkerError(self._death(what)) from exc
            answer = self._recv(REPLY_TIMEOUT_S, what)
        if answer[0] == "fail":  # a bug in one request, the worker goes on
            raise RuntimeError(f"the digital twin worker failed the {what}: {answer[1]}")
        return answer

    def step(self, insertion_mm: float, rotation_deg: float, slot: int) -> StepReply:
        reply: StepReply = self._request(("step", insertion_mm, rotation_deg, slot),
                                         "frame step")[1]
        return reply

    def roadmap(self) -> np.ndarray:
        image: np.ndarray = self._request(("roadmap",), "roadmap")[1]
        return image

    def close(self, timeout_s: float = 2.0) -> None:
        """Ask the worker to end, join it (terminate/kill if it does not), unlink the memory."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._started:
                try:
                    if self._process.is_alive():
                        self._conn.send(("close",))
                except OSError:
                    pass
                self._process.join(timeout_s)
                for end in (self._process.terminate, self._process.kill):
                    if self._process.is_alive():
                        end()
                        self._process.join(1.0)
            self._conn.close()
            self.frames = []
            shm, self._shm = self._shm, None
            if shm is not None:
                try:
                    shm.close()
                except BufferError:  # a frame view still referenced: unmapped when freed
                    pass
                try:
                    shm.unlink()
                except FileNotFoundError:
                    pass


_Link = _LocalLink | _ProcessLink


class DigitalTwin:
    """The simulated rig of a RigConfig: phantom, wire, robot, camera and F/T sensor on the
    wall clock. insertion_mm: start with that much wire already inserted (the simulator walks
    there while the twin is built, ~12 ms per mm). The simulator and renderer run in a worker
    process started here (in_process=True: in the twin thread); sim_factory builds the
    simulator (tests). `start()` runs the thread, `close()` stops it and the worker."""

    def __init__(self, config: RigConfig, *, insertion_mm: float = 0.0,
                 in_process: bool = False, sim_factory: SimulatorFactory | None = None) -> None:
        sim_cfg = config.simulation
        self.config = config
        self.in_process = bool(in_process)
        self._sim_factory = sim_factory
        self.phantom = get_phantom(sim_cfg.phantom)
        self.mm_per_px = float(sim_cfg.mm_per_px)
        size = frame_size_px(config)
        rob = config.robot
        limits = rob.robot_limits()
        self._lock = threading.RLock()  # robot + block
        self._ft_lock = threading.Lock()
        self._frame_ready = threading.Condition(threading.Lock())  # camera bookkeeping + link
        self._link_lock = threading.Lock()  # opening, replacing and closing the worker
        self._block: Block | None = None
        self._down: str | None = None  # the worker is being restarted: why
        self._failed: str | None = None  # the worker failed for good: why
        self._failures: deque[float] = deque()
        self.worker_failures = 0
        self.worker_restarts = 0
        self.step_seconds = 0.0  # the last frame's simulator steps (in the worker)
        self.render_seconds = 0.0  # the last frame's rendering (in the worker)
        self.round_trip_seconds = 0.0  # the last frame's request to reply, in this thread
        self._wire_mm = np.zeros((0, 2))
        self._resultant = np.zeros(6)
        self._pose = (0.0, 0.0)  # the simulator's (insertion_mm, rotation_deg)
        self._link: _Link | None = self._open_link(float(insertion_mm), 0.0, strict=True)
        self._base_px = self._link.base_px
        self._walls_mm = self._link.walls_mm
        self._latest_slot = 0  # the frame buffer camera.grab() hands out
        self._available_unix: dict[int, float] = {}
        self._camera_due = 0  # frames due so far
        self._camera_grabbed = 0  # frames grabbed or dropped so far
        self._sim_robot = SimulatedRobot(limits, insertion_mm=self._pose[0])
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
        link = self._link
        if link is None:
            raise DeviceStateError("the digital twin is closed (start() opens it again)")
        return link.roadmap()

    def base_px(self) -> tuple[float, float]:
        """Pixel [x, y] where the analysis window starts (BASE_OFFSET_MM past the access)."""
        return self._base_px

    def trial_config(self) -> TrialConfig:
        """The analysis settings that fit the twin: scale calibration, the base point and the
        simulated wire, with the rig's [calibration]/[base]/[guidewire]/[segmentation]/[model]
        sections where the rig config gives them."""
        cfg = self.config
        base = self.base_px()
        segmentation = cfg.segmentation
        if "contact_distance_px" not in segmentation.model_fields_set:
            segmentation = segmentation.model_copy(
                update={"contact_distance_px": TWIN_CONTACT_DISTANCE_PX})
        return TrialConfig(
            calibration=cfg.calibration or CalibrationConfig(mm_per_px=self.mm_per_px),
            base=cfg.base or BaseConfig(point_px=[base[0], base[1]]),
            guidewire=cfg.guidewire or GuidewireConfig(profile=cfg.simulation.profile),
            segmentation=segmentation, model=cfg.model)

    def wall_polylines_mm(self) -> list[np.ndarray]:
        """The vessel walls as polylines (each (n, 2) mm, image frame): the physics' walls, as
        the camera draws them (computed once, by the worker)."""
        return [p.copy() for p in self._walls_mm]

    def wire_mm(self) -> np.ndarray:
        """The wire as drawn: (n, 2) mm from the image edge (sheath) to the tip."""
        return self._wire_mm

    def resultant(self) -> np.ndarray:
        """(fx, fy, fz, tx, ty, tz) true wire-on-phantom load now (N, N*mm)."""
        return self._resultant.copy()

    def pose(self) -> tuple[float, float]:
        """The simulated wire's (insertion_mm, rotation_deg) now."""
        return self._pose

    def block(self) -> Block | None:
        """The motion the simulator refuses now (a dead end), or None."""
        return self._block

    # --- the worker -------------------------------------------------------------------------
    def _open_link(self, insertion_mm: float, rotation_deg: float, strict: bool) -> _Link:
        """Start the engine at the pose (strict: a pose the simulator cannot reach raises;
        else the wire starts from the nearest pose it can) and take over its first state."""
        kind = _LocalLink if self.in_process else _ProcessLink
        link = kind(self.config, insertion_mm, rotation_deg, self._sim_factory, strict)
        self._apply(link.initial)
        return link

    def _apply(self, reply: StepReply) -> None:
        wire = np.asarray(reply.wire_mm, float)
        fx, fy, tz = reply.resultant
        if np.isfinite(wire).all() and math.isfinite(fx + fy + tz):  # never NaN
            self._wire_mm = wire
            self._resultant = np.array([fx, fy, 0.0, 0.0, 0.0, tz])
            self._pose = (float(reply.insertion_mm), float(reply.rotation_deg))
        self.step_seconds, self.render_seconds = reply.step_s, reply.render_s

    def down_message(self) -> str | None:
        """Why the twin cannot make frames now (its worker restarting or failed), or None."""
        return self._failed or self._down

    def raise_if_down(self) -> None:
        """TwinWorkerError while the worker is down or failed; DeviceStateError when closed."""
        down = self.down_message()
        if down is not None:
            raise TwinWorkerError(down)
        if self._link is None:
            raise DeviceStateError("the digital twin is closed (start() opens it again)")

    def _close_link(self) -> None:
        with self._link_lock:
            with self._frame_ready:  # no grab() is copying out of it once it is detached
                link, self._link = self._link, None
            if link is not None:
                link.close()

    def _worker_failed(self, exc: TwinWorkerError, external: Robot | None) -> None:
        """The worker died or hung: stop the robot with the reason, restart the worker at the
        last pose (MAX_RESTARTS a RESTART_WINDOW_S at most, then fail for good)."""
        if self._stop.is_set():
            return
        message = str(exc)
        self.tick_errors += 1
        self.worker_failures += 1
        self.last_error = message
        self._down = f"{message}; restarting it"
        with self._lock:
            if self._sim_robot.status().ok:
                self._sim_robot.emergency_stop(f"digital twin failed: {message}")
        if external is not None:
            try:
                external.stop()
            except Exception as stop_exc:  # reported; the restart goes on
                self.last_error = f"{message}; stopping the robot failed: {stop_exc}"
        now = time.monotonic()
        self._failures.append(now)
        while now - self._failures[0] > RESTART_WINDOW_S:
            self._failures.popleft()
        self._close_link()
        if len(self._failures) > MAX_RESTARTS:
            self._give_up(f"the digital twin worker failed {len(self._failures)} times in "
                          f"{RESTART_WINDOW_S:g} s, not restarted (last: {message})")
            return
        with self._link_lock:
            if self._stop.is_set():
                return
            try:
                link = self._open_link(*self._pose, strict=False)
            except Exception as start_exc:
                self._give_up(f"the digital twin worker could not be restarted: {start_exc} "
                              f"(after: {message})")
                return
            with self._frame_ready:
                self._link, self._latest_slot = link, 0
        self.worker_restarts += 1
        self._down = None

    def _give_up(self, message: str) -> None:
        self._failed, self._down, self.last_error = message, None, message
        self._stop.set()  # the thread ends: running is False, grab() raises the message

    # --- threads ----------------------------------------------------------------------------
    def follow(self, robot: Robot | None) -> None:
        """Drive the twin's wire from an external robot's telemetry (mixed rigs: a real robot
        with the simulated camera); None: back to the twin's own robot."""
        with self._lock:
            self._external = robot

    def start(self) -> None:
        """Start the real-time thread (idempotent); after close() or a failure the worker is
        started again at the last pose."""
        if self._thread is not None and self._thread.is_alive():
            return
        with self._link_lock:
            if self._link is None:
                link = self._open_link(*self._pose, strict=False)
                with self._frame_ready:
                    self._link, self._latest_slot = link, 0
        self._failed = self._down = None
        self._failures.clear()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="lumenforce-twin", daemon=True)
        self._thread.start()

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread and the robot, end the worker and free its shared memory."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._thread = None
        with self._lock:
            self._sim_robot.stop()
        self._close_link()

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
        new_frame = due > self._camera_due
        slot = (self._latest_slot + 1) % FRAME_SLOTS  # not the one grab() hands out
        if new_frame:  # the wire moves once per frame, just before its exposure
            link = self._link
            if link is None:
                raise DeviceStateError("the digital twin is closed")
            tel = robot_tel if external is None else external.telemetry()
            t0 = time.perf_counter()
            try:
                self._step_towards(link, tel.insertion_mm, tel.rotation_deg, external, slot)
            except TwinWorkerError as exc:
                self._worker_failed(exc, external)
                return
            self.round_trip_seconds = time.perf_counter() - t0
        with self._ft_lock:
            if t_s > self._sensor_sim.now_s:
                self._sensor_sim.advance_to(t_s)
        if new_frame:
            with self._frame_ready:
                self._latest_slot = slot
                self._camera_sim.advance_to(max(t_s, self._camera_sim.now_s))
                self._camera_due = due
                self._available_unix[due - 1] = time.time()
                for old in [k for k in self._available_unix if k < due - 64]:
                    del self._available_unix[old]
                self._frame_ready.notify_all()
        self.ticks += 1

    def _render_at(self, t_s: float) -> np.ndarray:
        """SimulatedCamera's render callback (called in grab(), under _frame_ready): the
        newest rendered frame's buffer, which the worker does not draw into meanwhile
        (SimulatedCamera copies it out)."""
        link = self._link
        if link is None or not link.frames:
            raise DeviceStateError("the digital twin is closed (start() opens it again)")
        return link.frames[self._latest_slot]

    # --- physics ----------------------------------------------------------------------------
    def _step_towards(self, link: _Link, insertion_mm: float, rotation_deg: float,
                      external: Robot | None, slot: int) -> None:
        """One frame: up to MAX_SUBSTEPS_PER_TICK simulator steps towards the robot's pose,
        honouring (and clearing) a block, and the frame rendered into `slot`."""
        ins, rot = self._pose
        target_ins, target_rot = float(insertion_mm), float(rotation_deg)
        if not (math.isfinite(target_ins) and math.isfinite(target_rot)):
            target_ins, target_rot = ins, rot  # no motion; the frame is still drawn
        target_ins = max(target_ins, 0.0)
        block = self._block
        if block is not None and (abs(ins - block.insertion_mm) >= UNBLOCK_MM
                                  or abs(rot - block.rotation_deg) >= ROTATION_RETRY_DEG):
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
        reply = link.step(target_ins, target_rot, slot)
        self._apply(reply)
        if reply.error is not None:
            self._blocked(reply, external)

    def _blocked(self, reply: StepReply, external: Robot | None) -> None:
        """Stop the robot at once and refuse the failing direction."""
        message = reply.error or "the simulator refused the step"
        block = Block(reply.insertion_mm, reply.rotation_deg, reply.error_insertion_sign,
                      reply.error_rotation_sign, message, time.time())
        with self._lock:
            self._block = block
            if external is None and self._sim_robot.status().ok:
                self._sim_robot.emergency_stop(message)  # stall: both axes stop at once
                self._sim_robot.reset()
        if external is not None:
            external.stop()

    def status(self) -> dict[str, Any]:
        """The twin's health: thread alive, ticks, errors, the block message, the worker."""
        block, link = self._block, self._link
        ins, rot = self._pose
        return {"running": self.running, "ticks": self.ticks, "tick_errors": self.tick_errors,
                "last_error": self.last_error, "blocked": None if block is None else block.message,
                "insertion_mm": ins, "rotation_deg": rot, "step_ms": 1e3 * self.step_seconds,
                "render_ms": 1e3 * self.render_seconds,
                "round_trip_ms": 1e3 * self.round_trip_seconds,
                "worker": {"mode": "thread" if self.in_process else "process",
                           "pid": None if link is None else link.pid,
                           "shm_name": getattr(link, "shm_name", None),
                           "alive": link is not None and link.alive,
                           "failures": self.worker_failures, "restarts": self.worker_restarts,
                           "down": self._down, "failed": self._failed}}

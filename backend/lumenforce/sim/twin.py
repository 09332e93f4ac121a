"""The real-time digital twin: simulated robot -> guidewire physics -> camera frames and F/T.

A thread runs the twin on its clock (lumenforce.clock: the system's, or a FakeClock in tests):
at every F/T sample time it advances the robot and feeds the sensor the wire's resultant on
the phantom; at every camera frame time it also steps the simulator towards the robot's
insertion and rotation (at most MAX_SUBSTEPS_PER_TICK steps of <= 0.5 mm per frame, so the
frame cadence holds; the simulator catches up on the next frames) and renders the frame that
became due (off the consumer's thread, like a camera's readout).

The simulator and the renderer (~15 ms of GIL-holding Python/numpy a 1080p frame) run in a
spawned worker process (sim/twin_link.py, sim/twin_engine.py), so the service's interpreter
only keeps the books: per frame the twin thread sends the target pose and receives the wire
polyline, the resultant and the simulator's pose; the frame itself is rendered into one of two
shared-memory buffers (the one the camera is not handing out) and copied once when
camera.grab() takes it. A worker that dies or stops answering is reported (status, the robot
emergency-stopped with the reason, camera.grab() raising TwinWorkerError) and restarted at the
last pose, at most MAX_RESTARTS times a minute; then the twin fails clearly. `in_process=True`
runs the same engine in the twin thread (quick unit tests).

A SimulationError (a dead end, no equilibrium) never reaches the thread's caller: the robot is
stopped at once (as a servo stalls against the blocked wire), the motion in the failing
direction is refused (like a travel limit) and the message shows in the robot's telemetry and
status until the wire is retracted or turned. The wire state is never replaced by a non-finite
one. `.robot`, `.camera` and `.ft_sensor` (devices/twin_devices.py) implement the device
Protocols and are thread safe; the twin drives them through their public methods.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from ..clock import SYSTEM_CLOCK, Clock
from ..devices.protocols import DeviceStateError, Robot
from ..devices.sim_ft import SimulatedForceSensor
from ..devices.sim_robot import SimulatedRobot
from ..devices.twin_devices import (
    Block,
    TwinCamera,
    TwinForceSensor,
    TwinRobot,
    TwinWorkerError,
)
from .phantom_library import get_phantom
from .twin_engine import SimulatorFactory, StepReply, TwinSpec
from .twin_link import FRAME_SLOTS, Link, LocalLink, ProcessLink

ROTATION_RETRY_DEG = 2.0  # turning this far from a blocked pose lets the blocked push retry
UNBLOCK_MM = 0.25  # moving the wire this far from a blocked pose clears the block
MAX_RESTARTS = 3  # worker restarts allowed within RESTART_WINDOW_S
RESTART_WINDOW_S = 60.0
TICK_ERROR_PAUSE_S = 0.05  # after a failed tick (a bug), the thread waits this long


class DigitalTwin:
    """The simulated rig of a TwinSpec: phantom, wire, robot, camera and F/T sensor on a clock.
    insertion_mm: start with that much wire already inserted (the simulator walks there while
    the twin is built, ~12 ms per mm). The simulator and renderer run in a worker process
    started here (in_process=True: in the twin thread); sim_factory builds the simulator
    (tests). `start()` runs the thread, `close()` stops it and the worker."""

    def __init__(self, spec: TwinSpec, *, insertion_mm: float = 0.0, in_process: bool = False,
                 sim_factory: SimulatorFactory | None = None, clock: Clock = SYSTEM_CLOCK
                 ) -> None:
        self.spec = spec
        self.in_process = bool(in_process)
        self._sim_factory = sim_factory
        self._clock = clock
        self.phantom = get_phantom(spec.phantom)
        self.mm_per_px = float(spec.mm_per_px)
        self._lock = threading.Lock()  # the external robot
        self._link_lock = threading.Lock()  # opening, replacing and closing the worker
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
        self._link: Link | None = self._open_link(float(insertion_mm), 0.0, strict=True)
        # twin time starts once the worker is up (spawning it takes seconds): no backlog
        self._t0_mono = clock.monotonic()
        self._t0_unix = clock.time()
        self._base_px = self._link.base_px
        self._walls_mm = self._link.walls_mm
        self._latest_slot = 0  # the frame buffer the camera hands out
        self._frames_due = 0  # frames rendered and delivered so far
        self.robot = TwinRobot(SimulatedRobot(spec.limits, insertion_mm=self._pose[0]))
        self.camera = TwinCamera(spec.fps, spec.size_px, self.down_message,
                                 start_unix_s=self._t0_unix)
        self.camera.attach(self._link.frames[0])
        self.ft_sensor = TwinForceSensor(
            SimulatedForceSensor(lambda t: tuple(self._resultant), rate_hz=spec.ft_rate_hz,
                                 seed=spec.seed), self.down_message)
        self._external: Robot | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.ticks = 0
        self.tick_errors = 0
        self.last_error = ""

    # --- clock ------------------------------------------------------------------------------
    def now_s(self) -> float:
        """Twin time (s): the clock's time since construction; every device's t_s uses it."""
        return self._clock.monotonic() - self._t0_mono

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
        return self.robot.block

    # --- the worker -------------------------------------------------------------------------
    def _open_link(self, insertion_mm: float, rotation_deg: float, strict: bool) -> Link:
        """Start the engine at the pose (strict: a pose the simulator cannot reach raises;
        else the wire starts from the nearest pose it can) and take over its first state."""
        kind = LocalLink if self.in_process else ProcessLink
        link = kind(self.spec, insertion_mm, rotation_deg, self._sim_factory, strict)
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

    def _attach(self, link: Link | None) -> None:
        """Hand the camera the link's first buffer (None: detach; no copy runs after)."""
        self._latest_slot = 0
        self.camera.attach(None if link is None else link.frames[0])

    def _close_link(self) -> None:
        with self._link_lock:
            link, self._link = self._link, None
            self._attach(None)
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
        self.robot.fault(f"digital twin failed: {message}")
        if external is not None:
            try:
                external.stop()
            except Exception as stop_exc:  # reported; the restart goes on
                self.last_error = f"{message}; stopping the robot failed: {stop_exc}"
        now = self._clock.monotonic()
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
            self._link = link
            self._attach(link)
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
                self._link = link
                self._attach(link)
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
        self.robot.stop()
        self._close_link()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        fps, ft_rate = self.spec.fps, self.spec.ft_rate_hz
        while not self._stop.is_set():
            now = self.now_s()
            next_frame = (math.floor(now * fps + 1e-9) + 1) / fps
            next_ft = (math.floor(now * ft_rate + 1e-9) + 1) / ft_rate
            wait = min(next_frame, next_ft) - self.now_s()
            if wait > 0 and self._clock.wait(self._stop, wait):
                break
            try:
                self.tick(self.now_s())
            except Exception as exc:  # a bug must not kill the twin: report, go on
                self.tick_errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                self._clock.wait(self._stop, TICK_ERROR_PAUSE_S)

    def tick(self, t_s: float) -> None:
        """Advance everything to twin time t_s (s): robot, simulator, sensor, camera."""
        robot_tel = self.robot.advance_to(t_s)
        with self._lock:
            external = self._external
        due = math.floor(t_s * self.spec.fps + 1e-9)
        new_frame = due > self._frames_due
        slot = (self._latest_slot + 1) % FRAME_SLOTS  # not the one the camera hands out
        link = self._link
        if new_frame:  # the wire moves once per frame, just before its exposure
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
        self.ft_sensor.advance_to(t_s)
        if new_frame and link is not None and link.frames:
            self._latest_slot = slot
            self._frames_due = due
            self.camera.deliver(link.frames[slot], t_s, self._clock.time())
        self.ticks += 1

    # --- physics ----------------------------------------------------------------------------
    def _step_towards(self, link: Link, insertion_mm: float, rotation_deg: float,
                      external: Robot | None, slot: int) -> None:
        """One frame: up to MAX_SUBSTEPS_PER_TICK simulator steps towards the robot's pose,
        honouring (and clearing) a block, and the frame rendered into `slot`."""
        ins, rot = self._pose
        target_ins, target_rot = float(insertion_mm), float(rotation_deg)
        if not (math.isfinite(target_ins) and math.isfinite(target_rot)):
            target_ins, target_rot = ins, rot  # no motion; the frame is still drawn
        target_ins = max(target_ins, 0.0)
        block = self.robot.block
        if block is not None and (abs(ins - block.insertion_mm) >= UNBLOCK_MM
                                  or abs(rot - block.rotation_deg) >= ROTATION_RETRY_DEG):
            self.robot.set_block(None)  # the wire moved another way (targets clamped): retry
            block = None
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
        self.robot.set_block(Block(reply.insertion_mm, reply.rotation_deg,
                                   reply.error_insertion_sign, reply.error_rotation_sign,
                                   message, self._clock.time()))
        if external is None:
            self.robot.stall(message)  # both axes stop at once
        else:
            external.stop()

    def status(self) -> dict[str, Any]:
        """The twin's health: thread alive, ticks, errors, the block message, the worker."""
        block, link = self.robot.block, self._link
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

"""The digital twin's physics and rendering (a TwinSpec), in a child process or in-thread.

`TwinEngine` owns the GuidewireSimulator and the PhantomCamera: `advance(insertion, rotation)`
takes up to MAX_SUBSTEPS_PER_TICK steps of <= 0.5 mm / 10 deg towards the (already clamped)
target pose and `render(out)` draws the frame into a caller's buffer. Both are pure
Python/numpy and hold the GIL for ~15 ms a frame at 1080p, which is why the twin runs them in
`worker_main` in a spawned process (sim/twin_link.py): the twin thread sends ("step",
insertion_mm, rotation_deg, slot) each frame period and gets a StepReply back (small: the wire
polyline and numbers); the frame goes into slot `slot` of a shared-memory buffer, never through
the pipe.

The worker ends on ("close",), when the pipe closes or when its parent process is gone, so a
crashed service never leaves it running.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any

import cv2
import numpy as np

from ..core.profiles import get_profile
from ..devices.protocols import RobotLimits
from ..workers import serve_requests
from .camera_view import PhantomCamera
from .distance_grid import smooth_wall_polylines_mm
from .navigation import GuidewireSimulator, NavigationSettings, SimulationError, WireState
from .phantom import Phantom
from .phantom_library import get_phantom
from .trial import BASE_OFFSET_MM

MAX_SUBSTEPS_PER_TICK = 4  # simulator steps (<= 0.5 mm each) per tick; the rest next tick
PHANTOM_FRAME_MM = (216.0, 384.0)  # (height, width) of the library phantoms' frame
SUBSTEP_DEG = 10.0

SimulatorFactory = Callable[[Phantom, dict[str, Any], NavigationSettings], GuidewireSimulator]
"""Builds the twin's simulator (phantom, material, settings); a picklable top-level callable
when the twin runs in a worker process (tests inject simulator faults with it)."""


@dataclass(frozen=True)
class TwinSpec:
    """What the digital twin simulates: the phantom (by name), wire-wall friction mu, the
    wire's profile, the camera's scale (mm/px), size (height, width px; None: the phantom's
    frame at that scale) and rate (1/s), the F/T rate (1/s), the robot's limits and the noise
    seed. Picklable: it is what the worker process is started with."""

    phantom: str = "aortic-arch"
    mu: float = 0.05
    profile: str = "stiff-035"
    mm_per_px: float = 0.2
    height_px: int | None = None
    width_px: int | None = None
    fps: float = 30.0
    ft_rate_hz: float = 60.0
    limits: RobotLimits = field(default_factory=RobotLimits)
    seed: int = 0

    @property
    def size_px(self) -> tuple[int, int]:
        """(height, width) px of the twin's camera."""
        return (self.height_px or round(PHANTOM_FRAME_MM[0] / self.mm_per_px),
                self.width_px or round(PHANTOM_FRAME_MM[1] / self.mm_per_px))


@dataclass(frozen=True)
class StepReply:
    """The wire after an advance: polyline (n, 2) mm from the image edge to the tip, resultant
    (fx N, fy N, tz N*mm) on the phantom, the simulator's pose, and the SimulationError message
    of a refused substep with its insertion/rotation directions (+1/-1/0), plus timings (s)."""

    wire_mm: np.ndarray
    resultant: tuple[float, float, float]
    insertion_mm: float
    rotation_deg: float
    error: str | None = None
    error_insertion_sign: int = 0
    error_rotation_sign: int = 0
    step_s: float = 0.0
    render_s: float = 0.0


def _sign(x: float, eps: float = 1e-9) -> int:
    return 1 if x > eps else (-1 if x < -eps else 0)


class TwinEngine:
    """Simulator + camera of a TwinSpec, starting at (insertion_mm, rotation_deg);
    strict=False (a restart): a pose the simulator cannot walk to falls back to no rotation,
    then to the start, and the twin thread steps it on from there."""

    def __init__(self, spec: TwinSpec, insertion_mm: float = 0.0, rotation_deg: float = 0.0,
                 sim_factory: SimulatorFactory | None = None, *, strict: bool = True) -> None:
        self.phantom = get_phantom(spec.phantom)
        material = get_profile(spec.profile).case_fields()
        factory = sim_factory or GuidewireSimulator
        self.sim = factory(self.phantom, material, NavigationSettings(mu=spec.mu))
        self.mm_per_px = float(spec.mm_per_px)
        size = spec.size_px
        self.view = PhantomCamera(self.phantom, self.mm_per_px, size_px=size,
                                  wire_radius_mm=self.sim.radius_mm)
        self._rng = np.random.default_rng(spec.seed)
        self._roadmap_rng = np.random.default_rng(spec.seed + 1)
        access = np.asarray(self.phantom.access_point_mm, float)
        direction = np.asarray(self.phantom.access_direction, float)
        self.base_mm = access + BASE_OFFSET_MM * direction
        edge_mm = 2.0 * (size[0] + size[1]) * self.mm_per_px  # the sheath to the image edge
        self._proximal = access[None, :] - direction[None, :] * np.linspace(edge_mm, 0, 50)[:, None]
        if insertion_mm > 0 or rotation_deg != 0:  # not strict: the nearest reachable pose
            start = self.sim.state
            for ins, rot in ((insertion_mm, rotation_deg), (insertion_mm, 0.0))[:1 + (not strict)]:
                try:
                    self.sim.step(max(float(ins), 0.0), float(rot))
                    break
                except SimulationError:
                    self.sim.state = start
                    if strict:
                        raise
        self._wire_mm = self._wire_polyline(self.sim.state)
        fx, fy, tz = self.sim.resultant_on_phantom(self.sim.state)
        self._resultant = (float(fx), float(fy), float(tz))

    def base_px(self) -> tuple[float, float]:
        """Pixel [x, y] where the analysis window starts (BASE_OFFSET_MM past the access)."""
        px = self.view.mm_to_px(self.base_mm[None, :])[0]
        return float(px[0]), float(px[1])

    def wall_polylines_mm(self) -> list[np.ndarray]:
        """The vessel walls (each (n, 2) mm, image frame) the physics pushes the wire off and
        the camera draws (`distance_grid.smooth_wall_polylines_mm`)."""
        return smooth_wall_polylines_mm(self.phantom, self.sim.radius_mm)

    def roadmap(self) -> np.ndarray:
        """The empty vessel image (H, W) uint8 with sensor noise."""
        return self.view.roadmap(self._roadmap_rng)

    def _wire_polyline(self, state: WireState) -> np.ndarray:
        shape = self.sim.shape_world(state)
        if len(shape) < 2:
            return self._proximal.copy()
        return np.vstack([self._proximal, shape[1:, 1:3]])

    def reply(self, **extra: Any) -> StepReply:
        """The present wire as a StepReply."""
        state = self.sim.state
        return StepReply(self._wire_mm, self._resultant, float(state.insertion_mm),
                         float(state.rotation_deg), **extra)

    def advance(self, insertion_mm: float, rotation_deg: float) -> StepReply:
        """Up to MAX_SUBSTEPS_PER_TICK steps towards the target pose; a SimulationError (or a
        non-finite state) keeps the last good state and is returned with its directions."""
        t0 = time.perf_counter()
        target_ins, target_rot = max(float(insertion_mm), 0.0), float(rotation_deg)
        error: dict[str, Any] = {}
        for _ in range(MAX_SUBSTEPS_PER_TICK):
            state = self.sim.state
            d_ins = target_ins - state.insertion_mm
            d_rot = target_rot - state.rotation_deg
            if abs(d_ins) < 1e-6 and abs(d_rot) < 1e-6:
                break
            scale = min(1.0, self.sim.settings.substep_mm / max(abs(d_ins), 1e-12),
                        SUBSTEP_DEG / max(abs(d_rot), 1e-12))
            ins = state.insertion_mm + d_ins * scale
            rot = state.rotation_deg + d_rot * scale
            try:
                new = self.sim.step(ins, rot)
                if not (np.all(np.isfinite(new.xy)) and np.all(np.isfinite(new.point_force_N))):
                    raise SimulationError(f"non-finite wire state at {ins:.2f} mm")
                wire = self._wire_polyline(new)
                fx, fy, tz = (float(v) for v in self.sim.resultant_on_phantom(new))
                if not (np.isfinite(wire).all() and math.isfinite(fx + fy + tz)):
                    raise SimulationError(f"non-finite wire shape or load at {ins:.2f} mm")
            except SimulationError as exc:
                self.sim.state = state
                error = {"error": str(exc), "error_insertion_sign": _sign(d_ins),
                         "error_rotation_sign": _sign(d_rot)}
                break
            self._wire_mm = wire
            self._resultant = (fx, fy, tz)
        return self.reply(step_s=time.perf_counter() - t0, **error)

    def render(self, out: np.ndarray) -> float:
        """Draw the present wire into out (H, W) uint8; returns the seconds it took."""
        t0 = time.perf_counter()
        np.copyto(out, self.view.frame(self._wire_mm, self._rng))
        return time.perf_counter() - t0


def slot_views(shm: SharedMemory, size_px: tuple[int, int], slots: int) -> list[np.ndarray]:
    """The `slots` (H, W) uint8 frame buffers laid out one after the other in shm."""
    n = size_px[0] * size_px[1]
    return [np.ndarray(size_px, np.uint8, buffer=shm.buf, offset=k * n) for k in range(slots)]


def worker_main(conn: Connection, spec: TwinSpec, insertion_mm: float, rotation_deg: float,
                shm_name: str, slots: int, sim_factory: SimulatorFactory | None,
                parent_pid: int, strict: bool = True) -> None:
    """The worker process: builds the engine at the pose, renders it into slot 0, answers
    ("ready", StepReply, base_px, wall polylines) (or ("error", message)), then serves requests:
    ("step", insertion_mm, rotation_deg, slot) -> ("step", StepReply) with the frame in slot;
    ("roadmap",) -> ("roadmap", image); ("close",) ends it. A bug in a request is answered
    with ("fail", message) and the worker goes on."""
    cv2.setNumThreads(1)  # the service's cores are for the analysis and the server
    shm: SharedMemory | None = None
    frames: list[np.ndarray] = []
    try:
        try:
            engine = TwinEngine(spec, insertion_mm, rotation_deg, sim_factory, strict=strict)
            shm = SharedMemory(name=shm_name)
            frames = slot_views(shm, spec.size_px, slots)
            render_s = engine.render(frames[0])
        except Exception as exc:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
            return
        conn.send(("ready", engine.reply(render_s=render_s), engine.base_px(),
                   engine.wall_polylines_mm()))

        def handle(request: tuple[Any, ...]) -> tuple[Any, ...]:
            if request[0] == "step":
                _, ins, rot, slot = request
                reply = engine.advance(ins, rot)
                return ("step", replace(reply, render_s=engine.render(frames[slot])))
            if request[0] == "roadmap":
                return ("roadmap", engine.roadmap())
            return ("fail", f"unknown request {request[0]!r}")

        serve_requests(conn, parent_pid, handle)
    finally:
        frames.clear()
        if shm is not None:
            shm.close()
        conn.close()

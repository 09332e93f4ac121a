"""Where the live loop's per-frame analysis runs: in a process of its own ("process", the
service's default: the solve and the segmentation never hold the interpreter the websocket
fan-out and REST run in) or in the loop's thread ("thread": quick tests, monkeypatching).

Both do the same thing through `analyze_live`: the frame analysed by the trial's
FrameAnalyzer, plus what the frame message needs of the analyzer (the centerline in mm,
decimated). The process gets each frame through one shared-memory buffer (the loop waits for
the answer before it writes the next frame), the analyzer's recipe (a picklable factory) when
it must be rebuilt, and answers with the result, whose segmentation stays behind.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import os
import secrets
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any, Protocol

import numpy as np

from ..analysis.pipeline import FrameAnalyzer, FrameResult
from ..workers import WorkerError, WorkerProcess, serve_requests
from . import messages as msg

ANALYSIS_MODES = ("process", "thread")
START_TIMEOUT_S = 120.0  # a first start imports numpy, OpenCV, scipy and the solver kernels
BUILD_TIMEOUT_S = 60.0  # the roadmap's segmentation and the model's set-up
FRAME_TIMEOUT_S = 60.0  # far past any frame: the monitoring watchdog has stopped the robot
SHM_PREFIX = "lumenforce_frame_"
PRELOAD_MODULE = "lumenforce.service.analysis_preload"


class AnalysisProcessError(WorkerError):
    """The analysis process died, is stuck past a deadline, or failed a request."""


@dataclass(frozen=True)
class AnalyzerView:
    """What the loop needs of the analyzer outside the analysis: the roadmap's vessel
    boundary (mm, for a CF map without a phantom model) and the frame's pixel scale and
    origin (mm, for the image message)."""

    boundary_mm: np.ndarray
    mm_per_px: tuple[float, float]
    origin_mm: tuple[float, float]

    @classmethod
    def of(cls, analyzer: FrameAnalyzer) -> AnalyzerView:
        probe = analyzer.plane.points_to_mm(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
        return cls(np.asarray(analyzer.boundary_mm, float),
                   (float(np.hypot(*(probe[1] - probe[0]))),
                    float(np.hypot(*(probe[2] - probe[0])))),
                   (float(probe[0, 0]), float(probe[0, 1])))


@dataclass
class LiveFrame:
    """One analysed live frame: the result (without its segmentation) and the centerline in
    the image mm frame, decimated for the message (None: no wire found)."""

    result: FrameResult
    centerline_mm: np.ndarray | None


def analyze_live(analyzer: FrameAnalyzer, image: np.ndarray, index: int, t_s: float,
                 rotation_deg: float | None, centerline_step_mm: float) -> LiveFrame:
    """The one per-frame live analysis, wherever it runs."""
    result = analyzer.analyze(image, index, t_s, rotation_deg)
    seg = result.segmentation
    centerline = None
    if seg is not None and seg.centerline.found and len(seg.centerline.points_px) >= 2:
        centerline = msg.decimate_polyline(analyzer.plane.points_to_mm(
            seg.centerline.points_px), centerline_step_mm)
    return LiveFrame(replace(result, segmentation=None), centerline)


class Analysis(Protocol):
    """Where the loop's analysis runs (see the module docstring); pid: its process (None:
    the caller's)."""

    @property
    def pid(self) -> int | None: ...

    def rebuild(self, factory: Callable[[], FrameAnalyzer]) -> AnalyzerView: ...

    def analyze(self, image: np.ndarray, index: int, t_s: float,
                rotation_deg: float | None) -> LiveFrame: ...

    def close(self) -> None: ...


class ThreadAnalysis:
    """The analysis in the caller's thread."""

    pid = None

    def __init__(self, centerline_step_mm: float) -> None:
        self.centerline_step_mm = centerline_step_mm
        self._analyzer: FrameAnalyzer | None = None

    def rebuild(self, factory: Callable[[], FrameAnalyzer]) -> AnalyzerView:
        self._analyzer = None
        analyzer = factory()
        self._analyzer = analyzer
        return AnalyzerView.of(analyzer)

    def analyze(self, image: np.ndarray, index: int, t_s: float,
                rotation_deg: float | None) -> LiveFrame:
        if self._analyzer is None:
            raise RuntimeError("no analyzer: rebuild() first")
        return analyze_live(self._analyzer, image, index, t_s, rotation_deg,
                            self.centerline_step_mm)

    def close(self) -> None:
        self._analyzer = None


class ProcessAnalysis:
    """The analysis in a worker process (started at once, in the background: the imports
    take seconds); a worker that dies is started again at the next rebuild(). cancel: set
    when the loop stops, so that no wait outlives it."""

    def __init__(self, centerline_step_mm: float, cancel: threading.Event | None = None
                 ) -> None:
        self.centerline_step_mm = centerline_step_mm
        self._cancel = cancel
        self._shm: SharedMemory | None = None
        self._worker: WorkerProcess | None = None
        self._ready = False
        self._start()

    @property
    def pid(self) -> int | None:
        return None if self._worker is None else self._worker.pid

    def _start(self) -> None:
        # forked from a server that imported the analysis and loaded its compiled kernels
        # once (a fresh interpreter would take seconds at every start), never from the
        # service itself, which has threads
        start_fork_server()
        self._worker = WorkerProcess("analysis process", worker_main, (os.getpid(),),
                                     context="forkserver", error=AnalysisProcessError)
        self._ready = False

    def _request(self, message: tuple[Any, ...], timeout_s: float, what: str) -> Any:
        assert self._worker is not None
        if not self._ready:
            answer = self._worker.recv(START_TIMEOUT_S, "start-up", self._cancel)
            if answer[0] != "ready":
                raise AnalysisProcessError(f"the analysis process could not start: "
                                           f"{answer[1]}")
            self._ready = True
        answer = self._worker.request(message, timeout_s, what, self._cancel)
        if answer[0] == "fail":
            raise AnalysisProcessError(f"the analysis process failed the {what}: {answer[1]}")
        return answer[1]

    def rebuild(self, factory: Callable[[], FrameAnalyzer]) -> AnalyzerView:
        if self._worker is None or not self._worker.alive:
            if self._worker is not None:
                self._worker.close()
            self._start()
        view: AnalyzerView = self._request(("build", factory), BUILD_TIMEOUT_S,
                                           "analyzer build")
        return view

    def _buffer(self, image: np.ndarray) -> SharedMemory:
        if self._shm is None or self._shm.size < image.nbytes:
            self._release_buffer()
            self._shm = SharedMemory(create=True, size=max(image.nbytes, 1),
                                     name=f"{SHM_PREFIX}{os.getpid()}_{secrets.token_hex(4)}")
        return self._shm

    def analyze(self, image: np.ndarray, index: int, t_s: float,
                rotation_deg: float | None) -> LiveFrame:
        if image.dtype != np.uint8 or image.ndim != 2:
            raise ValueError(f"a live frame must be (H, W) uint8, got {image.dtype} "
                             f"{image.shape}")
        shm = self._buffer(image)
        np.ndarray(image.shape, np.uint8, buffer=shm.buf)[...] = image
        frame: LiveFrame = self._request(
            ("frame", shm.name, image.shape, index, t_s, rotation_deg,
             self.centerline_step_mm), FRAME_TIMEOUT_S, f"analysis of frame {index}")
        return frame

    def _release_buffer(self) -> None:
        shm, self._shm = self._shm, None
        if shm is not None:
            shm.close()
            try:
                shm.unlink()
            except FileNotFoundError:
                pass

    def close(self) -> None:
        worker, self._worker = self._worker, None
        if worker is not None:
            worker.close()
        self._release_buffer()


def start_fork_server() -> None:
    """Start the analysis processes' fork server now, if it does not run yet: its imports
    take seconds, which a service start can spend beside its other start-up work."""
    multiprocessing.get_context("forkserver").set_forkserver_preload([PRELOAD_MODULE])
    multiprocessing.forkserver.ensure_running()


def make_analysis(mode: str, centerline_step_mm: float,
                  cancel: threading.Event | None = None) -> Analysis:
    """The Analysis of a `[live] analysis` mode."""
    if mode == "process":
        return ProcessAnalysis(centerline_step_mm, cancel)
    if mode == "thread":
        return ThreadAnalysis(centerline_step_mm)
    raise ValueError(f"analysis mode must be one of {ANALYSIS_MODES}, got {mode!r}")


def _handle(request: tuple[Any, ...], state: dict[str, Any]) -> Any:
    """One request's answer (state: the worker's analyzer and attached frame buffer)."""
    kind = request[0]
    if kind == "build":
        state["analyzer"] = None
        state["analyzer"] = request[1]()
        return AnalyzerView.of(state["analyzer"])
    if kind == "frame":
        _, name, shape, index, t_s, rotation, step_mm = request
        analyzer = state.get("analyzer")
        if analyzer is None:
            raise RuntimeError("no analyzer: the build failed or was not asked for")
        shm = state.get("shm")
        if shm is None or shm.name != name.lstrip("/"):
            if shm is not None:
                shm.close()
            state["shm"] = shm = SharedMemory(name=name)
        image = np.ndarray(shape, np.uint8, buffer=shm.buf)
        try:
            return analyze_live(analyzer, image, index, t_s, rotation, step_mm)
        finally:
            del image  # no view left on the buffer when it is closed
    raise ValueError(f"unknown request {kind!r}")


def worker_main(conn: Connection, parent_pid: int) -> None:
    """The analysis process: answers ("ready",) once imported and warm, then serves
    ("build", factory) -> ("ok", AnalyzerView) and ("frame", shm_name, shape, index, t_s,
    rotation_deg, step_mm) -> ("ok", LiveFrame); a request that raises is answered with
    ("fail", message) and the worker goes on; ("close",) or a gone parent ends it."""
    from ..core.fem.kernels import warm_up

    state: dict[str, Any] = {}
    try:
        warm_up()
        conn.send(("ready",))
        serve_requests(conn, parent_pid, lambda request: ("ok", _handle(request, state)))
    finally:
        shm = state.pop("shm", None)
        state.clear()
        if shm is not None:
            shm.close()
        conn.close()

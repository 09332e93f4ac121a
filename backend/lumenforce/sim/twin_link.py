"""How the digital twin reaches its engine (sim/twin_engine.py): in a spawned worker process
(_ProcessLink: a pipe for requests and replies, the frames in shared memory) or, for quick
tests, in the twin's own thread (_LocalLink). Both answer step() and roadmap() and hand out
their FRAME_SLOTS frame buffers; a worker that dies or stops answering raises TwinWorkerError.
"""

from __future__ import annotations

import os
import secrets
import threading
from dataclasses import replace
from multiprocessing.shared_memory import SharedMemory
from typing import Any

import numpy as np

from ..devices.twin_devices import TwinWorkerError
from ..workers import WorkerProcess
from .twin_engine import SimulatorFactory, StepReply, TwinEngine, TwinSpec, slot_views, worker_main

FRAME_SLOTS = 2  # shared-memory frame buffers: the one handed out + the one being drawn
SHM_PREFIX = "lumenforce_twin_"  # /dev/shm/<prefix><pid>_<hex>
START_TIMEOUT_S = 60.0  # spawn + imports + walking the wire to its pose
# a frame's step + render takes ~15-30 ms, but a hard pose (the wire deep and turned) on a
# loaded 2-core machine took over 5 s once (CI); the twin is declared failed only after this.
# It is not what keeps the robot safe meanwhile: with no frame the monitoring watchdog stops
# it after [safety] monitor_timeout_s (0.5 s)
REPLY_TIMEOUT_S = 20.0


class LocalLink:
    """The engine in the twin's own thread (in_process=True: quick tests, no worker)."""

    pid: int | None = None
    shm_name: str | None = None

    def __init__(self, spec: TwinSpec, insertion_mm: float, rotation_deg: float,
                 sim_factory: SimulatorFactory | None, strict: bool) -> None:
        self.engine = TwinEngine(spec, insertion_mm, rotation_deg, sim_factory, strict=strict)
        self.frames = [np.zeros(spec.size_px, np.uint8) for _ in range(FRAME_SLOTS)]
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


class ProcessLink:
    """The engine in a spawned daemon worker: a pipe for requests and replies, FRAME_SLOTS
    frame buffers in one shared-memory block (unlinked by close())."""

    def __init__(self, spec: TwinSpec, insertion_mm: float, rotation_deg: float,
                 sim_factory: SimulatorFactory | None, strict: bool) -> None:
        size = spec.size_px
        self._shm: SharedMemory | None = SharedMemory(
            create=True, size=FRAME_SLOTS * size[0] * size[1],
            name=f"{SHM_PREFIX}{os.getpid()}_{secrets.token_hex(4)}")
        self.shm_name = self._shm.name
        self.frames: list[np.ndarray] = []
        self._worker: WorkerProcess | None = None
        try:
            # spawned, never forked: the service has threads
            self._worker = WorkerProcess(
                "digital twin worker", worker_main,
                (spec, float(insertion_mm), float(rotation_deg), self.shm_name, FRAME_SLOTS,
                 sim_factory, os.getpid(), strict), context="spawn", error=TwinWorkerError)
            answer = self._worker.recv(START_TIMEOUT_S, "start-up")
            if answer[0] != "ready":
                raise TwinWorkerError(f"the digital twin worker could not start: {answer[1]}")
            self.initial: StepReply = answer[1]
            self.base_px: tuple[float, float] = answer[2]
            self.walls_mm: list[np.ndarray] = answer[3]
            self.frames = slot_views(self._shm, size, FRAME_SLOTS)
        except BaseException:
            self.close()
            raise
        self.pid = self._worker.pid

    @property
    def alive(self) -> bool:
        return self._worker is not None and self._worker.alive

    def _request(self, message: tuple[Any, ...], what: str) -> tuple[Any, ...]:
        worker = self._worker
        if worker is None:
            raise TwinWorkerError(f"the digital twin worker is closed (the {what})")
        answer = worker.request(message, REPLY_TIMEOUT_S, what)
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
        worker, self._worker = self._worker, None
        if worker is not None:
            worker.close(timeout_s)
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


Link = LocalLink | ProcessLink


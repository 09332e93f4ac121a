"""How the digital twin reaches its engine (sim/twin_engine.py): in a spawned worker process
(_ProcessLink: a pipe for requests and replies, the frames in shared memory) or, for quick
tests, in the twin's own thread (_LocalLink). Both answer step() and roadmap() and hand out
their FRAME_SLOTS frame buffers; a worker that dies or stops answering raises TwinWorkerError.
"""

from __future__ import annotations

import multiprocessing
import os
import secrets
import threading
import time
from dataclasses import replace
from multiprocessing.shared_memory import SharedMemory
from typing import Any

import numpy as np

from ..devices.twin_devices import TwinWorkerError
from .twin_engine import SimulatorFactory, StepReply, TwinEngine, TwinSpec, slot_views, worker_main

FRAME_SLOTS = 2  # shared-memory frame buffers: the one handed out + the one being drawn
SHM_PREFIX = "lumenforce_twin_"  # /dev/shm/<prefix><pid>_<hex>
START_TIMEOUT_S = 60.0  # spawn + imports + walking the wire to its pose
REPLY_TIMEOUT_S = 5.0  # a frame's step + render takes ~15-30 ms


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
        self._lock = threading.Lock()
        self._closed = False
        ctx = multiprocessing.get_context("spawn")  # never fork: the service has threads
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(
            target=worker_main, name="lumenforce-twin-worker", daemon=True,
            args=(child, spec, float(insertion_mm), float(rotation_deg), self.shm_name,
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


Link = LocalLink | ProcessLink


"""Long, independent work that a test needs, started with the session so that it runs while
the other tests do (tests/conftest.py starts it at the first test when a collected test asks
for it); the test then waits for it, on the process itself, never by sleeping.

The work runs at a lower priority (nice BACKGROUND_NICE) while the session has other tests to
run, so that it takes the cores the suite leaves idle without slowing the tests beside it,
and back at the normal priority once a test waits for it (`urgent`): a busy machine's other
load cannot then starve the one thing the suite is waiting for. Lowering a process' niceness
again needs the privilege to (CI runs as root); without it the work starts at the normal
priority instead.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

BACKGROUND_NICE = 19  # the lowest priority: only what the rest leaves idle


def _may_renice() -> bool:
    """Whether a niceness raised now can be lowered back to 0 later."""
    return os.name == "posix" and os.geteuid() == 0


NICE = BACKGROUND_NICE if _may_renice() else 0


def lower_priority() -> None:
    """In a background process (a pool's initializer): take the background niceness."""
    if NICE:
        os.nice(NICE)


def renice_threads(pid: int, niceness: int = 0) -> None:
    """Every thread of process pid at `niceness` (Linux nice values are per thread: a
    process' threads keep the one they were created with)."""
    with contextlib.suppress(OSError):
        for tid in os.listdir(f"/proc/{pid}/task"):
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, int(tid), niceness)


class Commands:
    """Child processes of one background job, each in a process group of its own (at the
    background niceness): the first command, then (from a thread waiting on it) the `then`
    commands side by side once it has succeeded. Each one's stderr goes to a file (no pipe
    fills up)."""

    def __init__(self, first: Sequence[str], stderr: Path,
                 then: dict[str, tuple[Sequence[str], Path]] | None = None) -> None:
        self._lock = threading.Lock()
        self._stopped = False
        self._urgent = False
        self._stderr_of: dict[str, Path] = {}
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._then = dict(then or {})
        self._then_started = threading.Event()
        with self._lock:
            self._spawn("first", first, stderr)
        self._thread = threading.Thread(target=self._start_then, name="background commands",
                                        daemon=True)
        self._thread.start()

    def _spawn(self, name: str, argv: Sequence[str], stderr: Path) -> None:
        with stderr.open("wb") as err:  # the child keeps its own descriptor
            # process_group=0: its own group (its pid), reniced and killed as one with the
            # processes it starts
            proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err,
                                    process_group=0)
        self.procs[name] = proc
        self._stderr_of[name] = stderr
        if NICE and not self._urgent:
            # from here (Popen returns once the child runs argv, in its group): a renice by
            # urgent() comes after this one, and the threads it starts inherit it
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PGRP, proc.pid, NICE)

    def _start_then(self) -> None:
        try:
            if self.procs["first"].wait() != 0:
                return
            with self._lock:
                if self._stopped:
                    return
                for name, (argv, stderr) in self._then.items():
                    self._spawn(name, argv, stderr)
        finally:
            self._then_started.set()

    def _groups(self) -> list[int]:
        return [proc.pid for proc in self.procs.values() if proc.poll() is None]

    def urgent(self) -> None:
        """A test waits for this work: from now on at the normal priority."""
        with self._lock:
            self._urgent = True
            if NICE:
                for group in self._groups():
                    with contextlib.suppress(OSError):
                        os.setpriority(os.PRIO_PGRP, group, 0)

    def wait(self, name: str, timeout_s: float) -> int:
        """Wait (at the normal priority) for command `name` to end, within timeout_s of this
        call (a `then` command: of the first's end); its return code. On a timeout
        everything is killed and TimeoutExpired raised."""
        self.urgent()
        if name != "first":
            self.wait("first", timeout_s)
            self._then_started.wait()
            if name not in self.procs:
                raise RuntimeError(f"{name} was not started: the first command failed "
                                   f"({self.stderr_text('first')})")
        proc = self.procs[name]
        try:
            return proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise

    def stderr_text(self, name: str) -> str:
        path = self._stderr_of[name]
        return path.read_text(errors="replace") if path.exists() else ""

    def stop(self) -> None:
        """Kill whatever still runs (idempotent)."""
        with self._lock:
            self._stopped = True
            for group in self._groups():
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(group, signal.SIGKILL)
        for proc in list(self.procs.values()):
            proc.wait()
        self._thread.join()


def python(*args: str) -> list[str]:
    """The argv of this interpreter running args."""
    return [sys.executable, *args]


class Pool:
    """A process pool (spawned interpreters at the background niceness) with calls
    submitted at the session's start; `result(future)` waits for one at the normal
    priority."""

    def __init__(self, workers: int) -> None:
        self._executor = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=lower_priority)

    def submit(self, fn: Callable, *args):  # noqa: ANN201 - a concurrent.futures.Future
        return self._executor.submit(fn, *args)

    def result(self, future, timeout_s: float):  # noqa: ANN001, ANN201
        """future's result, within timeout_s; its workers at the normal priority meanwhile
        (reniced at every round of the wait: a worker that was still starting lowers its
        own priority when it has started)."""
        deadline = time.monotonic() + timeout_s
        while True:
            if NICE:
                # the pool's own record of its worker processes (no public accessor)
                for pid in list(getattr(self._executor, "_processes", None) or {}):
                    renice_threads(pid, 0)
            try:
                return future.result(timeout=max(0.0, min(5.0, deadline - time.monotonic())))
            except concurrent.futures.TimeoutError:
                if time.monotonic() >= deadline:
                    raise

    def stop(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)

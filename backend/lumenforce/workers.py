"""A child process that answers requests over a pipe, one at a time (the twin's engine, the
live analysis): its death, or silence past a deadline, is an error that names it and how it
ended, never a hang. The child gets its end of the pipe as its target's first argument."""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any

from .errors import LumenForceError

POLL_S = 0.05  # how often a wait looks at the child's life and at its cancel event
PARENT_CHECK_S = 1.0  # an idle child looks this often whether its service still runs


class WorkerError(LumenForceError, RuntimeError):
    """The worker process died, did not answer in time, or is closed."""


class WorkerProcess:
    """A daemon child running target(conn, *args); request() sends one message and waits for
    its answer. context: a multiprocessing start method ("spawn", "forkserver"; never "fork":
    the service has threads). error: the exception class raised (a WorkerError subclass or
    any other exception class taking one message)."""

    def __init__(self, label: str, target: Callable[..., None], args: Sequence[Any] = (), *,
                 context: str = "spawn", error: type[Exception] = WorkerError) -> None:
        self.label = label
        self._error = error
        self._lock = threading.Lock()
        self._closed = False
        ctx = multiprocessing.get_context(context)
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(  # type: ignore[attr-defined]
            target=target, name=f"lumenforce-{label}", daemon=True, args=(child, *args))
        try:
            self._process.start()
        finally:
            child.close()
        self.pid = self._process.pid

    @property
    def alive(self) -> bool:
        return not self._closed and self._process.is_alive()

    def death(self, what: str) -> str:
        """How the worker ended, for an error message about `what` it was doing."""
        self._process.join(0.5)
        code = self._process.exitcode
        how = ("still running" if code is None else
               f"killed by signal {-code}" if code < 0 else f"exit code {code}")
        return f"the {self.label} (pid {self.pid}) died during the {what} ({how})"

    def recv(self, timeout_s: float, what: str,
             cancel: threading.Event | None = None) -> tuple[Any, ...]:
        """The next answer, waiting up to timeout_s (and no longer than cancel stays unset)."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                if self._conn.poll(max(0.0, min(POLL_S, deadline - time.monotonic()))):
                    answer: tuple[Any, ...] = self._conn.recv()
                    return answer
            except (EOFError, OSError) as exc:
                raise self._error(self.death(what)) from exc
            if not self._process.is_alive():
                raise self._error(self.death(what))
            if cancel is not None and cancel.is_set():
                raise self._error(f"the {self.label}'s {what} was cancelled")
            if time.monotonic() > deadline:
                raise self._error(f"the {self.label} (pid {self.pid}) did not answer the "
                                  f"{what} within {timeout_s:g} s")

    def request(self, message: tuple[Any, ...], timeout_s: float, what: str,
                cancel: threading.Event | None = None) -> tuple[Any, ...]:
        """Send one request and wait for its answer (one request at a time)."""
        with self._lock:
            if self._closed:
                raise self._error(f"the {self.label} is closed (the {what})")
            try:
                self._conn.send(message)
            except OSError as exc:
                raise self._error(self.death(what)) from exc
            return self.recv(timeout_s, what, cancel)

    def close(self, timeout_s: float = 2.0) -> None:
        """Ask the worker to end with ("close",), join it, terminate or kill it if it does
        not; safe to call twice. A request in progress is not waited for."""
        if self._closed:
            return
        self._closed = True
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


def parent_alive(pid: int) -> bool:
    """Whether the process that started the worker still runs (a forked worker's own parent
    may be a fork server, so the pid is asked, not getppid())."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def serve_requests(conn: Connection, parent_pid: int,
                   handle: Callable[[tuple[Any, ...]], tuple[Any, ...]]) -> None:
    """The child's side: answers each request with handle(request) until ("close",), a
    closed pipe or a gone parent. A request whose handling raises is answered with ("fail",
    message) and the child goes on."""
    while True:
        if not conn.poll(PARENT_CHECK_S):
            if not parent_alive(parent_pid):
                return
            continue
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return  # the service closed the pipe or died
        if request[0] == "close":
            return
        try:
            answer = handle(request)
        except Exception as exc:
            answer = ("fail", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}")
        try:
            conn.send(answer)
        except (EOFError, OSError):
            return
        except Exception as exc:  # an answer that does not pickle (nothing was sent)
            conn.send(("fail", f"the answer could not be sent: {type(exc).__name__}: {exc}"))

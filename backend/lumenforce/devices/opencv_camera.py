"""A camera over cv2.VideoCapture: the Camera Protocol for a device index, a video file or a
stream URL.

A grab thread reads continuously and keeps only the newest frame (grayscale (H, W) uint8, with
its monotonic exposure time t_s and wall time); grab() hands each frame out once. Resolution and
fps are requested from the config (CAP_PROP_FRAME_WIDTH/HEIGHT/FPS; a camera may ignore them,
size_px reports what it delivers). When frames stop (read fails, the source cannot be opened,
or no frame for `stall_s`), status() is not ok with the reason and the capture is reopened with
exponential backoff (backoff_s doubling to backoff_max_s). Video files are paced at the
configured fps and, at their end, LOOP by default (at_end="loop": a recorded phantom video
replays like a live camera); at_end="stop" reports "end of stream" and does not reconnect.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from lumenforce.devices.protocols import DeviceStatus, DeviceValueError, Frame


class CaptureLike(Protocol):
    """What the camera uses of cv2.VideoCapture (tests inject stand-ins)."""

    def isOpened(self) -> bool: ...  # noqa: N802 - OpenCV's name

    def read(self) -> tuple[bool, Any]: ...

    def set(self, prop: int, value: float) -> bool: ...

    def get(self, prop: int) -> float: ...

    def release(self) -> None: ...


def _default_capture(source: int | str) -> CaptureLike:
    import cv2

    cap: CaptureLike = cv2.VideoCapture(source)
    return cap


def parse_source(source: int | str) -> int | str:
    """A device index (an int, or a string of digits) or a file path / URL string."""
    if isinstance(source, int):
        if source < 0:
            raise DeviceValueError("camera.source", f"a device index must be >= 0, got {source}")
        return source
    text = str(source).strip()
    if not text:
        raise DeviceValueError("camera.source", "give a device index, a video file or a URL")
    return int(text) if text.isdigit() else text


class OpencvCamera:
    """See the module docstring. Call start(), then grab(); close() stops the thread."""

    def __init__(self, source: int | str, fps: float = 30.0, width: int | None = None,
                 height: int | None = None, *, at_end: Literal["loop", "stop"] = "loop",
                 backoff_s: float = 0.5, backoff_max_s: float = 10.0,
                 stall_s: float | None = None,
                 capture_factory: Callable[[int | str], CaptureLike] | None = None,
                 clock: Callable[[], float] = time.monotonic, name: str = "camera") -> None:
        self.source = parse_source(source)
        if not fps > 0:
            raise DeviceValueError("camera.fps", f"must be > 0, got {fps}")
        if at_end not in ("loop", "stop"):
            raise DeviceValueError("at_end", f"must be 'loop' or 'stop', got {at_end!r}")
        self._fps = float(fps)
        self.width, self.height = width, height
        self.at_end = at_end
        self.backoff_s, self.backoff_max_s = backoff_s, backoff_max_s
        self.stall_s = stall_s if stall_s is not None else max(2.0, 10.0 / self._fps)
        self.is_file = isinstance(self.source, str) and "://" not in self.source
        self.name = name
        self._factory = capture_factory or _default_capture
        self._clock = clock
        self._unix_offset_s = time.time() - clock()
        self._lock = threading.Lock()
        self._new_frame = threading.Condition(self._lock)  # wait_frame() wakes on a frame
        self._latest: Frame | None = None
        self._handed = -1
        self._count = 0
        self._size: tuple[int, int] | None = None
        self._reported_fps: float | None = None
        self._message = "not started"
        self._ok = False
        self._ended = False
        self._reconnects = 0
        self._last_frame_s: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- Camera Protocol ----------------------------------------------------------------------
    @property
    def fps(self) -> float:
        return self._fps

    @property
    def size_px(self) -> tuple[int, int]:
        """(height, width) of the frames delivered (the requested size before the first)."""
        with self._lock:
            if self._size is not None:
                return self._size
        return (self.height or 480, self.width or 640)

    @property
    def reported_fps(self) -> float | None:
        """The rate the capture reports (CAP_PROP_FPS), None when it reports none."""
        return self._reported_fps

    @property
    def reconnects(self) -> int:
        return self._reconnects

    def grab(self) -> Frame | None:
        with self._lock:
            frame = self._latest
            if frame is None or frame.index == self._handed:
                return None
            self._handed = frame.index
            return frame

    def wait_frame(self, timeout_s: float) -> bool:
        """Wait up to timeout_s for a frame not yet grabbed."""
        with self._new_frame:
            return self._new_frame.wait_for(
                lambda: self._latest is not None and self._latest.index != self._handed,
                max(0.0, timeout_s))

    def captured_unix_s(self, frame: Frame) -> float:
        """Wall time (s since the epoch) the frame was read."""
        return frame.t_s + self._unix_offset_s

    def status(self) -> DeviceStatus:
        with self._lock:
            ok, message, last = self._ok, self._message, self._last_frame_s
        if ok and last is not None and self._clock() - last > self.stall_s:
            return DeviceStatus(self.name, "real", False,
                                f"no frame from {self.source!r} for "
                                f"{self._clock() - last:.1f} s")
        return DeviceStatus(self.name, "real", ok, message)

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> None:
        """Start the grab thread (idempotent); opening failures are reported by status()."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="lumenforce-camera", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None

    def _set_state(self, ok: bool, message: str) -> None:
        with self._lock:
            self._ok, self._message = ok, message

    def _open(self) -> CaptureLike | None:
        import cv2

        if self.is_file and not Path(str(self.source)).is_file():
            self._set_state(False, f"video file {self.source!r} not found")
            return None
        try:
            cap = self._factory(self.source)
        except Exception as exc:  # noqa: BLE001 - any backend failure is a failed open
            self._set_state(False, f"cannot open {self.source!r}: {exc}")
            return None
        if not cap.isOpened():
            cap.release()
            self._set_state(False, f"cannot open {self.source!r} (no such device, "
                            "unreadable file or unreachable stream)")
            return None
        if not self.is_file:
            if self.width:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(self.width))
            if self.height:
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(self.height))
            cap.set(cv2.CAP_PROP_FPS, self._fps)
        reported = cap.get(cv2.CAP_PROP_FPS)
        self._reported_fps = float(reported) if reported and reported > 0 else None
        return cap

    def _run(self) -> None:
        import cv2

        backoff = self.backoff_s
        period = 1.0 / self._fps
        while not self._stop.is_set():
            cap = self._open()
            if cap is None:
                self._stop.wait(backoff)
                backoff = min(self.backoff_max_s, backoff * 2)
                self._reconnects += 1
                continue
            reason = ""
            delivered = 0
            next_t = self._clock()
            try:
                while not self._stop.is_set():
                    ok, image = cap.read()
                    if not ok or image is None:
                        if self.is_file and delivered > 0 and Path(str(self.source)).is_file():
                            if self.at_end == "stop":
                                self._ended = True
                                self._set_state(False, f"end of stream: {self.source!r}")
                                return
                            if cap.set(cv2.CAP_PROP_POS_FRAMES, 0.0):
                                delivered = 0
                                continue
                        reason = f"frames stopped from {self.source!r}"
                        break
                    backoff = self.backoff_s
                    self._publish(image, delivered if self.is_file else None)
                    delivered += 1
                    if self.is_file:
                        next_t += period
                        wait = next_t - self._clock()
                        if wait > 0:
                            self._stop.wait(wait)
                        else:
                            next_t = self._clock()
            finally:
                cap.release()
            if self._stop.is_set():
                break
            self._set_state(False, f"{reason}; reconnecting in {backoff:.1f} s")
            self._stop.wait(backoff)
            backoff = min(self.backoff_max_s, backoff * 2)
            self._reconnects += 1

    def _publish(self, image: Any, source_frame: int | None = None) -> None:
        """Hand out `image` as the newest frame; source_frame: its number in a video file."""
        import cv2

        arr = np.asarray(image)
        if arr.ndim == 3:
            arr = cv2.cvtColor(arr, cv2.COLOR_BGRA2GRAY if arr.shape[2] == 4
                               else cv2.COLOR_BGR2GRAY)
        if arr.dtype != np.uint8:
            arr = np.clip(arr, 0, 255).astype(np.uint8)
        arr = np.ascontiguousarray(arr)
        arr.setflags(write=False)
        t_s = self._clock()
        with self._lock:
            self._latest = Frame(self._count, t_s, arr, source_frame)
            self._count += 1
            self._size = (int(arr.shape[0]), int(arr.shape[1]))
            self._last_frame_s = t_s
            self._ok = True
            self._message = (f"{self.source!r}: {arr.shape[1]}x{arr.shape[0]} px at "
                             f"{self._fps:g} fps requested"
                             + (f", {self._reported_fps:g} reported" if self._reported_fps
                                else ""))
            self._new_frame.notify_all()

    @property
    def ended(self) -> bool:
        """True after a file's end with at_end="stop"."""
        return self._ended

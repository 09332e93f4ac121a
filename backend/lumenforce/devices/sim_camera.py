"""Simulated camera on an explicit clock: frames at 1/fps steps, newest wins.

Frame i is exposed at t_i = start_s + (i + 1) / fps. `grab()` returns the newest frame that is
due and not yet grabbed; frames that became due in between are dropped (counted, never rendered),
which is how a bounded "newest wins" capture slot behaves when the consumer is slower than the
camera.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from lumenforce.devices.protocols import (
    DeviceStateError,
    DeviceStatus,
    DeviceValueError,
    Frame,
    require_finite,
)


class SimulatedCamera:
    """Digital twin of the camera; implements `Camera`.

    render(t_s) -> (H, W) uint8 image of the scene at time t_s (s), with (H, W) == size_px.
    fps: frame rate (1/s). size_px: (height, width) in px. start_s: clock at construction (s).
    start_unix_s: the wall time of start_s (default: now), for captured_unix_s. Frames become
    due only through advance_to (the caller's clock), which wakes wait_frame.
    """

    def __init__(self, render: Callable[[float], np.ndarray], fps: float = 30.0,
                 size_px: tuple[int, int] = (1080, 1920), *, start_s: float = 0.0,
                 start_unix_s: float | None = None, name: str = "camera") -> None:
        self._fps = require_finite("fps", fps)
        if self._fps <= 0.0:
            raise DeviceValueError("fps", f"must be > 0, got {fps}")
        height, width = (int(n) for n in size_px)
        if height < 1 or width < 1:
            raise DeviceValueError("size_px", f"must be positive (height, width), got {size_px}")
        self._size_px = (height, width)
        self._render = render
        self._start_s = require_finite("start_s", start_s)
        self._unix_offset_s = (time.time() if start_unix_s is None
                               else require_finite("start_unix_s", start_unix_s)) - self._start_s
        self._due_changed = threading.Condition()
        self._now_s = self._start_s
        self._due = 0  # number of frames due so far
        self._grabbed_up_to = 0  # frames with index < this have been grabbed or dropped
        self.dropped_frames = 0
        self.name = name

    @property
    def fps(self) -> float:
        return self._fps

    @property
    def size_px(self) -> tuple[int, int]:
        return self._size_px

    @property
    def now_s(self) -> float:
        return self._now_s

    @property
    def frames_due(self) -> int:
        """How many frames have become due so far (the newest has index frames_due - 1)."""
        return self._due

    def frame_time_s(self, index: int) -> float:
        """Exposure time (s) of frame `index`."""
        return self._start_s + (index + 1) / self._fps

    def advance_to(self, t_s: float) -> int:
        """Make every frame due up to t_s (s) inclusive available; returns how many are waiting."""
        t_s = require_finite("t_s", t_s)
        if t_s < self._now_s:
            raise DeviceStateError(f"camera clock cannot go back from {self._now_s} s to {t_s} s")
        with self._due_changed:
            self._due = max(self._due, math.floor((t_s - self._start_s) * self._fps + 1e-9))
            self._now_s = t_s
            self._due_changed.notify_all()
            return self._due - self._grabbed_up_to

    def wait_frame(self, timeout_s: float) -> bool:
        """True as soon as a frame is due and not yet grabbed, False after timeout_s (s)."""
        with self._due_changed:
            return self._due_changed.wait_for(lambda: self._due > self._grabbed_up_to,
                                              max(float(timeout_s), 0.0))

    def captured_unix_s(self, frame: Frame) -> float:
        """Wall time of the frame's exposure (its t_s on the clock that start_unix_s fixes)."""
        return frame.t_s + self._unix_offset_s

    def grab(self) -> Frame | None:
        """The newest due frame not yet grabbed, or None; older waiting frames are dropped."""
        with self._due_changed:
            waiting = self._due - self._grabbed_up_to
            if waiting <= 0:
                return None
            self.dropped_frames += waiting - 1
            index = self._due - 1
            self._grabbed_up_to = self._due
        t_s = self.frame_time_s(index)
        image = np.asarray(self._render(t_s))
        if image.shape != self._size_px or image.dtype != np.uint8:
            raise DeviceValueError(
                "render", f"must return a {self._size_px} uint8 image, "
                f"got shape {image.shape} dtype {image.dtype}")
        image = image.copy()
        image.setflags(write=False)
        return Frame(index, t_s, image)

    def status(self) -> DeviceStatus:
        return DeviceStatus(self.name, "simulated", True,
                            f"{self._fps:g} fps, {self.dropped_frames} frames dropped")

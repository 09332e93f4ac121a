"""OpencvCamera with a video file written here and with sources that stop delivering."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from lumenforce.devices import Camera
from lumenforce.devices.opencv_camera import OpencvCamera, parse_source

W, H, N = 64, 48, 8


def write_video(path: Path, n: int = N) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (W, H))
    assert writer.isOpened()
    for i in range(n):
        writer.write(np.full((H, W, 3), 20 * i + 10, np.uint8))
    writer.release()
    return path


def wait(pred, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)  # polling with a deadline
    return False


def test_file_frames_timestamps_newest_only_and_looping(tmp_path) -> None:
    cam = OpencvCamera(str(write_video(tmp_path / "v.avi")), fps=100.0)
    assert isinstance(cam, Camera)
    cam.start()
    try:
        assert cam.wait_frame(3.0)
        frame = cam.grab()
        assert frame is not None and frame.image.shape == (H, W)
        assert frame.image.dtype == np.uint8 and not frame.image.flags.writeable
        assert cam.size_px == (H, W)
        seen = []
        deadline = time.monotonic() + 3
        while len(seen) < 3 * N and time.monotonic() < deadline:
            f = cam.grab()
            if f is not None:
                seen.append(f)
            time.sleep(0.002)  # polling with a deadline
        idx = [f.index for f in seen]
        assert idx == sorted(idx) and len(set(idx)) == len(idx)  # each frame once
        assert all(b.t_s > a.t_s for a, b in zip(seen, seen[1:], strict=False))
        assert max(idx) >= 2 * N  # looped past the file's end
        assert cam.status().ok
        assert abs(cam.captured_unix_s(seen[-1]) - time.time()) < 1.0
        levels = {int(f.image.mean()) for f in seen}
        assert len(levels) >= N - 1  # different frames of the file
    finally:
        cam.close()


def test_file_at_end_stop_reports_end_of_stream(tmp_path) -> None:
    cam = OpencvCamera(str(write_video(tmp_path / "v.avi")), fps=200.0, at_end="stop")
    cam.start()
    try:
        assert wait(lambda: cam.ended)
        status = cam.status()
        assert not status.ok and "end of stream" in status.message
    finally:
        cam.close()


def test_removed_file_reports_and_reconnects_with_backoff(tmp_path) -> None:
    path = write_video(tmp_path / "v.avi", n=4)
    cam = OpencvCamera(str(path), fps=50.0, backoff_s=0.05, backoff_max_s=0.2)
    cam.start()
    try:
        assert cam.wait_frame(3.0)
        path.unlink()
        assert wait(lambda: not cam.status().ok)
        assert "not found" in cam.status().message or "stopped" in cam.status().message
        assert wait(lambda: cam.reconnects >= 2)
        write_video(path, n=4)
        assert wait(lambda: cam.status().ok)
        assert cam.wait_frame(3.0)
    finally:
        cam.close()


class StoppingCapture:
    """A device capture that delivers `frames` frames, then read() fails."""

    opened: list[StoppingCapture] = []

    def __init__(self, source: int | str, frames: int = 3) -> None:
        self.left = frames
        self.props: dict[int, float] = {}
        StoppingCapture.opened.append(self)

    def isOpened(self) -> bool:  # noqa: N802
        return True

    def read(self) -> tuple[bool, np.ndarray | None]:
        time.sleep(0.005)  # the stand-in camera's frame time
        if self.left <= 0:
            return False, None
        self.left -= 1
        return True, np.zeros((int(self.props.get(cv2.CAP_PROP_FRAME_HEIGHT, 10)),
                               int(self.props.get(cv2.CAP_PROP_FRAME_WIDTH, 12)), 3), np.uint8)

    def set(self, prop: int, value: float) -> bool:
        self.props[prop] = value
        return True

    def get(self, prop: int) -> float:
        return self.props.get(prop, 0.0)

    def release(self) -> None:
        pass


def test_device_that_stops_is_not_ok_and_reopened_with_growing_backoff() -> None:
    StoppingCapture.opened = []
    cam = OpencvCamera(0, fps=30.0, width=32, height=24, backoff_s=0.05, backoff_max_s=0.4,
                       capture_factory=StoppingCapture)
    cam.start()
    try:
        assert cam.wait_frame(2.0)
        first = StoppingCapture.opened[0]
        assert first.props[cv2.CAP_PROP_FRAME_WIDTH] == 32.0
        assert first.props[cv2.CAP_PROP_FRAME_HEIGHT] == 24.0
        assert first.props[cv2.CAP_PROP_FPS] == 30.0
        assert cam.size_px == (24, 32)
        assert wait(lambda: not cam.status().ok)
        assert "frames stopped" in cam.status().message
        assert "reconnecting in" in cam.status().message
        assert wait(lambda: len(StoppingCapture.opened) >= 3)
    finally:
        cam.close()


def test_never_opening_source_and_stall_detection() -> None:
    class Closed(StoppingCapture):
        def isOpened(self) -> bool:  # noqa: N802
            return False

    cam = OpencvCamera("rtsp://nowhere/x", capture_factory=Closed, backoff_s=0.02)
    cam.start()
    try:
        assert wait(lambda: "cannot open" in cam.status().message)
        assert not cam.status().ok and cam.grab() is None
    finally:
        cam.close()

    clock = [0.0]
    cam = OpencvCamera(1, capture_factory=lambda s: StoppingCapture(s, frames=1), stall_s=1.0,
                       clock=lambda: clock[0], backoff_s=10.0)
    cam.start()
    try:
        assert cam.wait_frame(2.0)
        clock[0] = 5.0
        status = cam.status()
        assert not status.ok
    finally:
        cam.close()


def test_parse_source() -> None:
    assert parse_source("2") == 2 and parse_source(0) == 0
    assert parse_source(" rtsp://cam/1 ") == "rtsp://cam/1"
    with pytest.raises(ValueError, match="camera.source"):
        parse_source(" ")
    with pytest.raises(ValueError, match="camera.source"):
        parse_source(-1)

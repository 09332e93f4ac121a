"""VideoWriter: what OpenCV reads back (gray levels kept, FFV1 exactly), the size of a 1080p
trial video, odd frame sizes, and errors that name the file."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lumenforce.io.video_writer import VideoWriteError, VideoWriter


def _read_gray(path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, image = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image)
    cap.release()
    return frames


def _scene(h: int, w: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """A smooth gray background with a dark moving line and sensor noise (sigma 5)."""
    y, x = np.mgrid[0:h, 0:w]
    image = 90.0 + 60.0 * np.sin(x / w * 3.0) * np.cos(y / h * 2.0)
    image[np.abs(y - (h / 3 + 0.7 * k)) < 2.0] = 30.0
    return np.clip(image + rng.normal(0.0, 5.0, (h, w)), 0, 255).astype(np.uint8)


def test_h264_keeps_the_gray_levels_and_ffv1_every_bit(tmp_path):
    rng = np.random.default_rng(3)
    frames = [_scene(240, 320, k, rng) for k in range(20)]
    with VideoWriter(tmp_path / "v.mp4", 30.0, (240, 320)) as h264, \
            VideoWriter(tmp_path / "v.mkv", 30.0, (240, 320), lossless=True) as ffv1:
        for frame in frames:
            h264.write(frame)
            ffv1.write(frame)
        assert h264.frames_written == 20
    lossy, exact = _read_gray(tmp_path / "v.mp4"), _read_gray(tmp_path / "v.mkv")
    assert len(lossy) == len(exact) == 20
    assert all(np.array_equal(a, b) for a, b in zip(exact, frames, strict=True))
    for decoded, frame in zip(lossy, frames, strict=True):
        diff = cv2.GaussianBlur(decoded, (5, 5), 0).astype(float) - cv2.GaussianBlur(
            frame, (5, 5), 0)
        assert abs(diff.mean()) < 0.5  # full range: no level shift
        assert np.abs(diff).mean() < 2.5  # what is left is the sensor noise
    cap = cv2.VideoCapture(str(tmp_path / "v.mp4"))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(30.0)
    cap.release()


def test_a_1080p_trial_is_a_few_mb_per_minute(tmp_path):
    rng = np.random.default_rng(4)
    frames = [_scene(1080, 1920, k, rng) for k in range(30)]
    with VideoWriter(tmp_path / "v.mp4", 30.0, (1080, 1920)) as writer:
        for frame in frames:
            writer.write(frame)
    mb_per_min = (tmp_path / "v.mp4").stat().st_size / 1e6 * 60.0  # 30 frames = 1 s
    assert mb_per_min < 20.0, mb_per_min  # mp4v needed ~550 MB per minute


def test_odd_sizes_and_colour(tmp_path):
    rng = np.random.default_rng(5)
    with VideoWriter(tmp_path / "odd.mp4", 25.0, (241, 321)) as writer:
        writer.write(_scene(241, 321, 0, rng))
    assert _read_gray(tmp_path / "odd.mp4")[0].shape == (241, 321)
    colour = np.zeros((64, 96, 3), np.uint8)
    colour[:, :48] = (0, 200, 0)
    with VideoWriter(tmp_path / "c.mp4", 25.0, (64, 96), color=True) as writer:
        writer.write(colour)
    cap = cv2.VideoCapture(str(tmp_path / "c.mp4"))
    ok, image = cap.read()
    cap.release()
    assert ok and image.shape == (64, 96, 3)
    b, g, r = (int(v) for v in image[32, 20])
    assert g > 150 and b < 60 and r < 60


def test_errors_name_the_file_and_the_cause(tmp_path):
    with pytest.raises(VideoWriteError, match="nodir"):
        VideoWriter(tmp_path / "nodir" / "v.mp4", 30.0, (16, 16))
    with pytest.raises(VideoWriteError, match="fps"):
        VideoWriter(tmp_path / "v.mp4", 0.0, (16, 16))
    with pytest.raises(VideoWriteError, match="crf"):
        VideoWriter(tmp_path / "v.mp4", 30.0, (16, 16), crf=99)
    writer = VideoWriter(tmp_path / "v.mp4", 30.0, (16, 16))
    with pytest.raises(VideoWriteError, match=r"frame 0 is uint8 \(8, 16\), expected"):
        writer.write(np.zeros((8, 16), np.uint8))
    with pytest.raises(VideoWriteError, match="float64"):
        writer.write(np.zeros((16, 16)))
    writer.write(np.zeros((16, 16), np.uint8))
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(VideoWriteError, match="closed"):
        writer.write(np.zeros((16, 16), np.uint8))

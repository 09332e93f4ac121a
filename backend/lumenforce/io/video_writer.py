"""Video files written through PyAV (FFmpeg's libraries, codecs in the wheel).

H.264 (libx264) at a constant quality: a 1080p trial is a few MB per minute, where OpenCV's
mp4v needed ~70 Mbit/s. Gray frames go in full range (yuvj420p) so that a decoder gives back
the same gray levels (limited range shifts them by up to a level and a half); the encoder
drops the sensor noise, which the analysis blurs away anyway. FFV1 (lossless, .mkv) keeps
every level, for checks against the compressed file. Everything is read back with OpenCV.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from lumenforce.errors import LumenForceError

H264_CRF = 28  # x264's constant-rate factor: the noise goes, the wire and walls stay
H264_PRESET = "veryfast"


class VideoWriteError(LumenForceError, OSError):
    """The video file cannot be written, or a frame does not fit it."""


class VideoWriter:
    """Frames of size_hw (H, W) at fps [1/s] into path: 8-bit gray (H, W) frames, or BGR
    (H, W, 3) ones with color=True. lossless: FFV1 (use .mkv), else H.264 at crf."""

    def __init__(self, path: str | Path, fps: float, size_hw: tuple[int, int], *,
                 color: bool = False, lossless: bool = False, crf: int = H264_CRF,
                 preset: str = H264_PRESET) -> None:
        import av

        self.path = Path(path)
        self.size_hw = (int(size_hw[0]), int(size_hw[1]))
        self.color, self.lossless = bool(color), bool(lossless)
        if not (np.isfinite(fps) and 0 < fps <= 1000) or min(self.size_hw) <= 0:
            raise VideoWriteError(f"{self.path}: bad video fps {fps!r} or size {size_hw!r}")
        if not 0 <= crf <= 51:
            raise VideoWriteError(f"{self.path}: crf must be 0..51, got {crf}")
        height, width = self.size_hw
        even = height % 2 == 0 and width % 2 == 0
        options: dict[str, str] = {}
        if lossless:
            codec, pix_fmt = "ffv1", "bgr0" if color else "gray"
        else:  # 4:2:0 needs even sizes; 4:4:4 takes any
            codec = "libx264"
            pix_fmt = ("yuv420p" if even else "yuv444p") if color else (
                "yuvj420p" if even else "yuvj444p")
            options = {"crf": str(int(crf)), "preset": preset}
        self.frames_written = 0
        try:  # FFmpeg opens the file only at the first frame: fail here instead
            with self.path.open("wb"):
                pass
            self._container: Any = av.open(str(self.path), "w")
        except (OSError, av.FFmpegError) as exc:
            raise VideoWriteError(f"{self.path}: cannot be opened for writing "
                                  f"({getattr(exc, 'strerror', None) or exc})") from None
        try:
            stream: Any = self._container.add_stream(
                codec, rate=Fraction(fps).limit_denominator(1001))
            stream.width, stream.height = width, height
            stream.pix_fmt = pix_fmt
            stream.options = options
            self._stream = stream
        except (ValueError, av.FFmpegError) as exc:
            self._container.close()
            raise VideoWriteError(f"{self.path}: {codec} with {pix_fmt} is not available "
                                  f"({exc})") from None
        self._closed = False

    def write(self, frame: np.ndarray) -> None:
        """Append one frame (uint8; gray (H, W), or BGR (H, W, 3) when color)."""
        import av

        if self._closed:
            raise VideoWriteError(f"{self.path}: writer already closed")
        image = np.asarray(frame)
        want = (*self.size_hw, 3) if self.color else self.size_hw
        if image.shape != want or image.dtype != np.uint8:
            raise VideoWriteError(f"{self.path}: frame {self.frames_written} is "
                                  f"{image.dtype} {image.shape}, expected uint8 {want}")
        video_frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image),
                                                 format="bgr24" if self.color else "gray")
        self._mux(self._stream.encode(video_frame))
        self.frames_written += 1

    def _mux(self, packets: list[Any]) -> None:
        try:
            for packet in packets:
                self._container.mux(packet)
        except OSError as exc:
            raise VideoWriteError(f"{self.path}: write failed after {self.frames_written} "
                                  f"frames ({exc.strerror or exc})") from None

    def close(self) -> None:
        """Flush the encoder and finish the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mux(self._stream.encode(None))
        finally:
            self._container.close()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

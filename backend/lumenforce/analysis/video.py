"""Frame sources: a video file (anything cv2.VideoCapture reads) or a folder of numbered PNGs.

Frames come as (index, t_s, gray) with index 0, 1, ..., t_s = index / fps [s] and gray a
(H, W) uint8 image (BGR -> gray by cv2.cvtColor; 16-bit PNGs scaled by 1/257).
Frame rate: the ``fps`` argument wins; else the video's own rate; else (folders, or a video
reporting none) DEFAULT_FPS = 30 with ``fps_assumed = True`` so the caller can say so.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from lumenforce.errors import LumenForceError

Frame = tuple[int, float, np.ndarray]
"""(index, t_s [s], gray (H, W) uint8)."""
DEFAULT_FPS = 30.0
"""Frame rate assumed for a PNG folder (or a video without one) when none is given [1/s]."""


class VideoError(LumenForceError, ValueError):
    """A frame source that cannot be read; the message names the file (and frame)."""


class FrameSizeError(VideoError):
    """A frame whose size differs from the first; ``index``, ``expected`` and ``got`` (H, W)."""

    def __init__(self, source: str, index: int, expected: tuple, got: tuple) -> None:
        self.index, self.expected, self.got = index, expected, got
        super().__init__(f"{source}: frame {index}: size {got[0]}x{got[1]} (HxW) differs from "
                         f"the first frame's {expected[0]}x{expected[1]}")


_Item = Frame | VideoError


def _to_gray(image: np.ndarray) -> np.ndarray:
    """Gray uint8 of a decoded image: 2-D, BGR or BGRA; uint8 or uint16."""
    if image.dtype == np.uint16:
        image = np.round(image / 257.0).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise ValueError(f"unsupported pixel type {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    return np.ascontiguousarray(image)


def read_image_gray(path: str | Path, what: str = "image") -> np.ndarray:
    """Read an image file (any format cv2 decodes) as (H, W) uint8 gray; VideoError if not."""
    path = Path(path)
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise VideoError(f"{what} {path}: cannot read ({exc.strerror or exc})") from None
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise VideoError(f"{what} {path}: not a readable image file")
    try:
        return _to_gray(image)
    except ValueError as exc:
        raise VideoError(f"{what} {path}: {exc}") from None


def _numbered_pngs(folder: Path) -> list[Path]:
    """The folder's *.png files sorted by the last number in their name (natural order)."""
    numbered: dict[int, Path] = {}
    for p in folder.iterdir():
        if not (p.is_file() and p.suffix.lower() == ".png"):
            continue
        digits = re.findall(r"\d+", p.stem)
        if not digits:
            raise VideoError(f"frame folder {folder}: {p.name} has no frame number in its name")
        n = int(digits[-1])
        if n in numbered:
            raise VideoError(f"frame folder {folder}: {numbered[n].name} and {p.name} have the "
                             f"same frame number {n}")
        numbered[n] = p
    return [numbered[n] for n in sorted(numbered)]


class FrameSource:
    """Iterable of (index, t_s, gray uint8) frames with ``fps`` [1/s], ``frame_count`` (int or
    None if unknown), ``size`` (H, W) of the first frame and ``fps_assumed``.

    Each ``iter()`` starts again at frame 0. A frame of another size raises FrameSizeError
    (an unreadable PNG a VideoError); the iterator stays usable, so a caller that wants to
    go on calls ``next()`` again and gets the following frame.
    """

    def __init__(self, path: Path, fps: float | None) -> None:
        self.path = path
        self._files: list[Path] | None = None
        if path.is_dir():
            self._files = _numbered_pngs(path)
            if not self._files:
                raise VideoError(f"frame folder {path}: no PNG frames (zero frames)")
            native = None
            self.frame_count: int | None = len(self._files)
            first = read_image_gray(self._files[0], "frame 0")
        else:
            cap = self._capture()
            try:
                native = cap.get(cv2.CAP_PROP_FPS)
                count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
                ok, bgr = cap.read()
            finally:
                cap.release()
            if not ok or bgr is None:
                raise VideoError(f"video {path}: no frames could be read (zero frames)")
            self.frame_count = count if count > 0 else None
            first = _to_gray(bgr)
        if fps is not None and not (np.isfinite(fps) and fps > 0):
            raise VideoError(f"{path}: fps must be > 0, got {fps!r}")
        if fps is None and native is not None and np.isfinite(native) and native > 0:
            fps = float(native)
        self.fps_assumed = fps is None
        self.fps = float(DEFAULT_FPS if fps is None else fps)
        self.size: tuple[int, int] = (int(first.shape[0]), int(first.shape[1]))

    def _capture(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            cap.release()
            raise VideoError(f"video {self.path}: cannot be opened as a video")
        return cap

    def _check(self, index: int, gray: np.ndarray) -> _Item:
        if gray.shape != self.size:
            return FrameSizeError(str(self.path), index, self.size, gray.shape)
        return index, index / self.fps, gray

    def _iter_files(self, start: int) -> Iterator[_Item]:
        assert self._files is not None
        for index, file in enumerate(self._files[start:], start):
            try:
                frame = read_image_gray(file, f"frame {index}")
            except VideoError as exc:
                yield exc
                continue
            yield self._check(index, frame)

    def _iter_video(self, start: int) -> Iterator[_Item]:
        cap = self._capture()
        try:
            # frames before `start` are decoded and dropped (grab, no colour conversion):
            # exact where a container's seek lands on a keyframe's neighbour instead
            index = 0
            while index < start:
                if not cap.grab():
                    return
                index += 1
            while True:
                ok, bgr = cap.read()
                if not ok or bgr is None:
                    return
                yield self._check(index, _to_gray(bgr))
                index += 1
        finally:
            cap.release()

    def __iter__(self) -> Iterator[Frame]:
        return self.frames_from(0)

    def frames_from(self, start: int) -> Iterator[Frame]:
        """The frames from index `start` on (indices and times as from frame 0)."""
        if start < 0:
            raise ValueError(f"start frame must be >= 0, got {start}")
        return _Resumable(self._iter_files(start) if self._files is not None
                          else self._iter_video(start))

    def __len__(self) -> int:
        """Known frame count (a video's may be the container's estimate); TypeError if None."""
        if self.frame_count is None:
            raise TypeError(f"{self.path}: frame count unknown")
        return self.frame_count


class _Resumable(Iterator[Frame]):
    """Raises the errors a frame generator yields, so one bad frame does not end iteration."""

    def __init__(self, inner: Iterator[_Item]) -> None:
        self._inner = inner

    def __next__(self) -> Frame:
        item = next(self._inner)
        if isinstance(item, VideoError):
            raise item
        return item


def open_frames(path: str | Path, fps: float | None = None) -> FrameSource:
    """Open a video file or a folder of numbered PNG frames (see :class:`FrameSource`)."""
    path = Path(path)
    if not path.exists():
        raise VideoError(f"{path}: no such video file or frame folder")
    return FrameSource(path, fps)

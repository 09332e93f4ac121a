"""Overlay video: each frame with the wire, the vessel boundary, contacts and force arrows.

Colours (BGR): wire centerline green, boundary blue, contacts red circles, force arrows yellow
with "id: f N" labels. Pixel frame: x right, y down; points may be sub-pixel.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from lumenforce.errors import LumenForceError
from lumenforce.io.video_writer import VideoWriteError, VideoWriter

GREEN, BLUE, RED = (0, 255, 0), (255, 0, 0), (0, 0, 255)
YELLOW, WHITE = (0, 255, 255), (255, 255, 255)
_SHIFT = 4  # sub-pixel bits of cv2 drawing
OverlayContact = tuple[Sequence[float], Sequence[float], float, int]
"""(point_px [x, y], force direction in px [dx, dy] (any length), magnitude [N], contact_id)."""


class OverlayError(LumenForceError, OSError):
    """The overlay video cannot be written, or a frame does not fit it."""


def _fixed(points: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(points, dtype=float) * (1 << _SHIFT)).astype(np.int32)


class OverlayWriter:
    """H.264 video of annotated frames of ``size`` (H, W) at ``fps`` [1/s].

    Arrows are ``arrow_px_per_N`` px long per newton (default 0.5 * min(H, W), so 0.1 N is
    5 % of the smaller image side), capped at 0.45 * min(H, W).
    """

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int],
                 arrow_px_per_N: float | None = None) -> None:
        self.path, self.size = Path(path), (int(size[0]), int(size[1]))
        if not (np.isfinite(fps) and fps > 0) or min(self.size) <= 0:
            raise OverlayError(f"{self.path}: bad overlay fps {fps!r} or size {size!r}")
        short = min(self.size)
        self.arrow_px_per_N = 0.5 * short if arrow_px_per_N is None else float(arrow_px_per_N)
        self._max_arrow = 0.45 * short
        self._thick = max(1, round(short / 400))
        self.frames_written = 0
        try:
            self._writer = VideoWriter(self.path, float(fps), self.size, color=True)
        except VideoWriteError as exc:
            raise OverlayError(f"{exc} (overlay video)") from None

    def _check(self, name: str, array: np.ndarray) -> None:
        if array.shape[:2] != self.size:
            raise OverlayError(f"{self.path}: frame {self.frames_written}: {name} size "
                               f"{array.shape[0]}x{array.shape[1]} differs from the overlay's "
                               f"{self.size[0]}x{self.size[1]} (HxW)")

    def render(self, frame_gray: np.ndarray, centerline_px: np.ndarray | None = None,
               boundary_edges_mask: np.ndarray | None = None,
               contacts: Sequence[OverlayContact] = (), label: str | None = None) -> np.ndarray:
        """The annotated BGR frame (without writing it)."""
        frame = np.asarray(frame_gray)
        self._check("frame", frame)
        img = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR) if frame.ndim == 2 else frame.copy()
        t = self._thick
        if boundary_edges_mask is not None:
            mask = np.asarray(boundary_edges_mask)
            self._check("boundary mask", mask)
            img[mask > 0] = BLUE
        if centerline_px is not None and len(centerline_px) >= 2:
            pts = _fixed(np.asarray(centerline_px, dtype=float).reshape(-1, 2))
            cv2.polylines(img, [pts], False, GREEN, t, cv2.LINE_AA, _SHIFT)
        font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.4 * t
        for point, direction, magnitude, cid in contacts:
            p = np.asarray(point, dtype=float)
            cv2.circle(img, tuple(_fixed(p)), 6 * t << _SHIFT, RED, t, cv2.LINE_AA, _SHIFT)
            d = np.asarray(direction, dtype=float)
            norm = float(np.hypot(*d))
            length = min(abs(float(magnitude)) * self.arrow_px_per_N, self._max_arrow)
            if norm > 0 and np.isfinite(length) and length >= 1:
                tip = p + d / norm * length
                cv2.arrowedLine(img, tuple(_fixed(p)), tuple(_fixed(tip)), YELLOW, t,
                                cv2.LINE_AA, _SHIFT, 0.25)
            text = f"{cid}: {magnitude:.3f} N"
            org = (int(p[0]) + 8 * t, int(p[1]) - 8 * t)
            cv2.putText(img, text, org, font, scale, YELLOW, t, cv2.LINE_AA)
        if label:
            cv2.putText(img, label, (8 * t, 20 * t), font, 1.5 * scale, WHITE, t, cv2.LINE_AA)
        return img

    def write(self, frame_gray: np.ndarray, centerline_px: np.ndarray | None = None,
              boundary_edges_mask: np.ndarray | None = None,
              contacts: Sequence[OverlayContact] = (), label: str | None = None) -> None:
        """Draw and append one frame (see :meth:`render`)."""
        image = self.render(frame_gray, centerline_px, boundary_edges_mask, contacts, label)
        try:
            self._writer.write(image)
        except VideoWriteError as exc:
            raise OverlayError(str(exc)) from None
        self.frames_written += 1

    def close(self) -> None:
        try:
            self._writer.close()
        except VideoWriteError as exc:
            raise OverlayError(str(exc)) from None

    def __enter__(self) -> OverlayWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Data types of image segmentation (pixel frame: x right, y down, origin at the top-left
pixel's centre). Pure: numpy arrays and frozen dataclasses."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np


@dataclass(frozen=True)
class SegmentationParams:
    """Parameters of the segmentation (seed paper, "Image segmentation and contact tracking")."""

    blur_ksize: int = 5  # Gaussian kernel (px), odd
    canny_aperture: int = 3  # Sobel aperture of Canny
    canny_ratio: float = 5.0  # high threshold / low threshold
    canny_high: float | None = None  # None: chosen from the roadmap's gradient statistics
    wire_polarity: Literal["dark", "bright"] = "dark"
    wire_threshold: Literal["otsu"] | int = "otsu"  # or a fixed gray level 0-255
    morph_kernel_px: int = 3  # dilate then erode (closing) of the wire mask
    step_px: float = 2.0  # step of the search window along the wire
    window_half_px: float = 12.0  # half length of the search window normal to the wire
    min_run_px: int = 2  # tip: where the run of wire pixels across the window falls below this
    max_gap_steps: int = 4  # steps without wire that are bridged (small gaps) before the tip
    contact_distance_px: float = 3.0  # centerline closer than this to the boundary: contact
    base_fit_px: float = 25.0  # centerline length over which the base tangent is fitted


@dataclass(frozen=True)
class VesselBoundary:
    """Vessel wall edges of a roadmap (empty-vessel) frame.

    edges: (H, W) uint8, 255 on boundary pixels. points_px: (n, 2) float [x, y] of the edge
    pixels, each moved sub-pixel (< 0.5 px) to the gradient peak across the edge.
    distance_px: (H, W) float32, distance of every pixel to the nearest edge pixel.
    nearest: (H, W) int32, index into points_px of that nearest edge pixel. lumen_side: (n, 2)
    unit vectors at the edge pixels pointing into the lumen (from the roadmap's gradient), or
    None when it could not be told; the contact normal uses the wire's side instead then.
    roadmap_blurred: (H, W) uint8, the blurred roadmap (the empty vessel), subtracted from a
    frame around the wire so that wall steps next to it neither bias nor attract its centroid;
    None: the wire's background is estimated from each frame alone.
    """

    edges: np.ndarray
    points_px: np.ndarray
    distance_px: np.ndarray
    nearest: np.ndarray
    lumen_side: np.ndarray | None = None
    roadmap_blurred: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.edges.shape  # type: ignore[return-value]


@dataclass(frozen=True)
class Centerline:
    """The wire's centerline from the base to the tip, sub-pixel, resampled uniformly.

    points_px: (n, 2) [x, y], base first. s_px: (n,) arc length from the base (px), along the
    smoothed centerline. found: False when no wire was seen at the base. proximal_px: (m, 2)
    the wire behind the base (towards the sheath), nearest first; empty when not seen.
    """

    points_px: np.ndarray
    s_px: np.ndarray
    found: bool = True
    proximal_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def length_px(self) -> float:
        return float(self.s_px[-1]) if len(self.s_px) else 0.0


@dataclass(frozen=True)
class ImageContact:
    """A contact seen in one frame, in pixels: the centerline sample of closest approach.

    index: centerline sample index; s_px its arc length; point_px the centerline point;
    wall_px the nearest boundary point; normal the unit wall normal pointing into the lumen
    (towards the wire); distance_px centerline-to-boundary distance there; at_tip: the wire's
    end is what touches (its closest approach is the end: a tip pressed into the wall).
    """

    index: int
    s_px: float
    point_px: np.ndarray
    wall_px: np.ndarray
    normal: np.ndarray
    distance_px: float
    at_tip: bool = False


@dataclass(frozen=True)
class FrameSegmentation:
    """Everything one frame gives: status "ok" or "no_wire"; centerline; contacts."""

    status: str
    centerline: Centerline
    contacts: tuple[ImageContact, ...] = field(default_factory=tuple)

"""Vessel boundary of a roadmap (empty-vessel) frame: blur, Canny, sub-pixel edge points, the
distance to the nearest edge, and which side of each edge is lumen.

Lumen side rule: the lumen is the region between the walls, so the image border is mostly
background. When the border's median gray is below the gray at the edges (which lie halfway
between lumen and background), the lumen is the brighter side and lumen_side points up the
roadmap's gradient; otherwise down it. When the two levels are too close to tell, lumen_side is
None.
"""

from __future__ import annotations

import cv2
import numpy as np

from .types import SegmentationParams, VesselBoundary

_WIRE_DILATE_PX = 5  # a given wire mask is dilated by this kernel before removing edges
_SIDE_MIN_GRAY = 4.0  # border vs edge gray difference needed to tell the lumen side


def otsu_level(hist: np.ndarray) -> int:
    """Otsu threshold of a histogram (bins,): the last bin of the lower class."""
    h = np.asarray(hist, dtype=np.float64).ravel()
    bins = np.arange(len(h), dtype=np.float64)
    w0 = np.cumsum(h)
    m0 = np.cumsum(h * bins)
    total, mean_total = w0[-1], m0[-1]
    w1 = total - w0
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mean_total * w0 - total * m0) ** 2 / (w0 * w1)
    between[~np.isfinite(between)] = -1.0
    return int(np.argmax(between))


def auto_canny_high(magnitude: np.ndarray) -> float:
    """Canny high threshold from a gradient magnitude image (H, W) float32 (Sobel units):
    Otsu's split between the flat (noise) pixels and the edge flanks, at least 6 times the
    median magnitude (the noise level of a mostly flat roadmap)."""
    top = float(magnitude.max())
    if top <= 0:
        return 1.0
    scaled = cv2.convertScaleAbs(magnitude, alpha=255.0 / top)
    hist = cv2.calcHist([scaled], [0], None, [256], [0, 256])
    level = (otsu_level(hist) + 0.5) * top / 255.0
    return max(level, 6.0 * float(np.median(magnitude[::4, ::4])), 1.0)


def bilinear(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Values (n,) float64 of a float32 image at points (n, 2) [x, y], edge-replicated."""
    n = len(points)
    width = 4096  # cv2.remap takes maps narrower than SHRT_MAX
    rows = max(-(-n // width), 1)
    flat = np.zeros((rows * width, 2), np.float32)
    flat[:n] = points
    maps = flat.reshape(rows, width, 2)
    out = cv2.remap(image, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(-1)[:n].astype(np.float64)


def _subpixel(xs: np.ndarray, ys: np.ndarray, gx: np.ndarray, gy: np.ndarray,
              magnitude: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge points (n, 2) moved to the peak of the gradient magnitude along the gradient
    (within half a pixel): the vertex of a parabola through its logarithm, exact for the
    Gaussian gradient profile of a blurred step; and the unit gradients (n, 2) there."""
    g = np.stack([gx[ys, xs], gy[ys, xs]], axis=1).astype(np.float64)
    g /= np.maximum(np.hypot(*g.T), 1e-12)[:, None]
    p = np.stack([xs, ys], axis=1).astype(np.float64)
    m_minus, m_plus = (np.log(np.maximum(bilinear(magnitude, q), 1e-6)) for q in (p - g, p + g))
    m0 = np.log(np.maximum(magnitude[ys, xs].astype(np.float64), 1e-6))
    curv = m_minus - 2.0 * m0 + m_plus
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(curv < 0, 0.5 * (m_minus - m_plus) / curv, 0.0)
    delta = np.clip(np.nan_to_num(delta), -0.5, 0.5)
    return p + delta[:, None] * g, g


def _lumen_sign(blurred: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> float:
    """+1 when the lumen is brighter than the background, -1 darker, 0 when unknown."""
    border = np.concatenate([blurred[0], blurred[-1], blurred[:, 0], blurred[:, -1]])
    diff = float(np.median(blurred[ys, xs])) - float(np.median(border))
    return 0.0 if abs(diff) < _SIDE_MIN_GRAY else float(np.sign(diff))


def vessel_boundary(roadmap_gray: np.ndarray, params: SegmentationParams,
                    wire_mask: np.ndarray | None = None) -> VesselBoundary:
    """Walls of the vessel in a roadmap frame (H, W) uint8 (seed paper: Gaussian 5, Canny with
    Sobel aperture 3 and low:high = 1:canny_ratio). wire_mask (H, W): pixels of a wire in the
    roadmap, whose edges are dropped and under which the stored roadmap is inpainted."""
    k = params.blur_ksize
    blurred = cv2.GaussianBlur(roadmap_gray, (k, k), 0)
    gx = cv2.Sobel(blurred, cv2.CV_32F, 1, 0, ksize=params.canny_aperture)
    gy = cv2.Sobel(blurred, cv2.CV_32F, 0, 1, ksize=params.canny_aperture)
    magnitude = cv2.magnitude(gx, gy)
    high = params.canny_high if params.canny_high is not None else auto_canny_high(magnitude)
    edges = cv2.Canny(blurred, high / params.canny_ratio, high,
                      apertureSize=params.canny_aperture, L2gradient=True)
    roadmap = blurred
    if wire_mask is not None:
        kernel = np.ones((_WIRE_DILATE_PX, _WIRE_DILATE_PX), np.uint8)
        covered = cv2.dilate((wire_mask > 0).astype(np.uint8), kernel)
        edges[covered > 0] = 0
        roadmap = cv2.inpaint(blurred, covered, 3, cv2.INPAINT_TELEA)
    ys, xs = np.nonzero(edges)
    if len(xs) == 0:
        shape = edges.shape
        return VesselBoundary(edges, np.zeros((0, 2)), np.full(shape, np.inf, np.float32),
                              np.full(shape, -1, np.int32), None, roadmap)
    points, gradient = _subpixel(xs, ys, gx, gy, magnitude)
    distance, labels = cv2.distanceTransformWithLabels(
        np.where(edges > 0, 0, 255).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5,
        labelType=cv2.DIST_LABEL_PIXEL)
    lut = np.zeros(int(labels.max()) + 1, np.int32)
    lut[labels[ys, xs]] = np.arange(len(xs), dtype=np.int32)
    sign = _lumen_sign(blurred, xs, ys)
    lumen_side = sign * gradient if sign else None
    return VesselBoundary(edges, points, distance, lut[labels], lumen_side, roadmap)


def edge_polylines_px(edges: np.ndarray, min_points: int = 8, tolerance_px: float = 0.7
                      ) -> list[np.ndarray]:
    """The edge pixels of a boundary (H, W mask, nonzero on edges) as open polylines (each
    (n, 2) float [x, y] px, simplified to tolerance_px), for drawing the walls: each edge pixel
    is drawn once (a one-pixel edge's contour goes out and back; the way back is dropped),
    runs shorter than min_points pixels (specks) are left out."""
    mask = (np.asarray(edges) > 0).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    seen = np.zeros(mask.shape, dtype=bool)
    runs: list[np.ndarray] = []

    def keep(run: list[tuple[int, int]]) -> None:
        if len(run) >= 2:
            pts = np.asarray(run, dtype=np.int32).reshape(-1, 1, 2)
            runs.append(cv2.approxPolyDP(pts, tolerance_px, False).reshape(-1, 2)
                        .astype(float))

    for contour in contours:
        points = contour.reshape(-1, 2)
        if len(np.unique(points, axis=0)) < min_points:
            continue  # a speck
        run: list[tuple[int, int]] = []
        previous: tuple[int, int] | None = None
        for x, y in points:
            here = (int(x), int(y))
            if seen[y, x]:
                if run:  # end the run on this (drawn) pixel: no gap between runs
                    keep([*run, here])
                run = []
            else:
                seen[y, x] = True
                if not run and previous is not None:
                    run.append(previous)  # start from the drawn pixel before it
                run.append(here)
            previous = here
        keep(run)
    return runs

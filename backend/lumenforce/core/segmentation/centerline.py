"""The wire's centerline by a moving search window normal to it (seed paper, Algorithm 1).

From the base, windows of 2 * window_half_px across the wire are placed step_px apart along the
predicted curve (the last centroids' tangent and curvature); BATCH windows are sampled at once
and accepted in order until the wire drifts off-centre, when the prediction is renewed. In each
window the wire is the mask run nearest the centre; its centre is the contrast-weighted centroid
(roadmap minus frame when a roadmap is given, so wall steps beside the wire do not pull it).
Up to max_gap_steps windows without wire are bridged; the tip is where the run falls below
min_run_px, refined along the axis to the half-contrast point less the wire's half width.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

from .profiles import Sampler, centroids, half_widths, nearest_runs
from .types import Centerline, SegmentationParams

BATCH = 8  # windows sampled together at first; doubled while the prediction holds
MIN_BATCH, MAX_BATCH = 4, 64
TIP_BACK_PX = 8.0  # the tip's axial profile starts this far before the last centroid
SAMPLE_PX = 0.5  # sample spacing along a window
SPACING_PX = 1.0  # spacing of the resampled centerline
SMOOTH_PX = 15  # Savitzky-Golay window (cubic) of the centerline smoothing
FIT_POINTS = 10  # centroids the tangent and curvature are fitted to
MAX_CURVATURE = 0.05  # 1/px, bound of the predicted curvature
MAX_LENGTH_PX = 20000.0
PROXIMAL_PX = 80.0  # tracked behind the base (when the wire is there) for the base tangent


def not_found() -> Centerline:
    return Centerline(np.zeros((0, 2)), np.zeros(0), found=False)


def _circle_directions(sampler: Sampler, base: np.ndarray, radius: float,
                       min_run_px: float) -> list[np.ndarray]:
    """Unit directions (2,) from base to the centres of the wire runs on a circle around it."""
    n = max(int(np.ceil(2 * np.pi * radius / SAMPLE_PX)), 16)
    phi = 2 * np.pi * np.arange(n) / n
    x, y = base[0] + radius * np.cos(phi), base[1] + radius * np.sin(phi)
    raw, mask = sampler.raw(x[None, :], y[None, :])
    on = (raw[0] > sampler.level) if mask is None else mask[0] > 0
    if on.all() or not on.any():
        return []
    k0 = int(np.argmin(on))
    on = np.roll(on, -k0)
    edges = np.diff(np.concatenate([[0], on.astype(int), [0]]))
    firsts, lasts = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    out = []
    for a, b in zip(firsts, lasts, strict=True):
        if (b - a + 1.5) * 2 * np.pi * radius / n >= min_run_px:  # half a sample of slack
            angle = 2 * np.pi * (k0 + 0.5 * (a + b)) / n
            out.append(np.array([np.cos(angle), np.sin(angle)]))
    return out


def _choose(directions: list[np.ndarray], base: np.ndarray, shape: tuple[int, int],
            hint: np.ndarray | None) -> np.ndarray:
    """The direction along hint, else the one heading away from the nearest image border."""
    if hint is None:
        h, w = shape
        gaps = [base[0], w - 1 - base[0], base[1], h - 1 - base[1]]
        inward = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        hint = inward[int(np.argmin(gaps))]
    return max(directions, key=lambda d: float(d @ np.asarray(hint, float)))


def _windows(p: np.ndarray, t: np.ndarray, kappa: float, s: np.ndarray,
             u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centres (K, 2), normals (K, 2) and sample points x, y (K, M) of windows at arc
    lengths s (K,) ahead of p along the arc of unit tangent t and curvature kappa."""
    n = np.array([-t[1], t[0]])
    centres = p + np.outer(s, t) + np.outer(0.5 * kappa * s * s, n)
    angle = kappa * s
    normals = np.outer(np.cos(angle), n) - np.outer(np.sin(angle), t)
    x = centres[:, :1] + normals[:, :1] * u
    y = centres[:, 1:] + normals[:, 1:] * u
    return centres, normals, x, y


def _fit(points: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Position, unit tangent and curvature at the last of points (n, 2) from a quadratic
    fit in the frame of the previous tangent t."""
    p = points[-1]
    if len(points) < 4:
        chord = p - points[0]
        length = float(np.hypot(*chord))
        return p, (chord / length if length > 1 else t), 0.0
    n = np.array([-t[1], t[0]])
    d = points - p
    v = np.vander(d @ t, 3)
    c, b, a = np.linalg.solve(v.T @ v, v.T @ (d @ n))
    tangent = t + b * n
    kappa = float(np.clip(2 * c / (1 + b * b) ** 1.5, -MAX_CURVATURE, MAX_CURVATURE))
    return p + a * n, tangent / np.hypot(*tangent), kappa


def _tip(sampler: Sampler, points: np.ndarray, t: np.ndarray, kappa: float, u: np.ndarray,
         reach: float) -> np.ndarray | None:
    """The tip: along the axis from TIP_BACK_PX before the last centroid, where the contrast
    first falls to half the wire's (past its peak on the wire), less the wire's half width
    (half maximum across the last centroids' windows); None when it cannot be told."""
    n = np.array([-t[1], t[0]])
    inner = points[-FIT_POINTS:]
    normals = np.diff(inner, axis=0)
    normals = np.stack([-normals[:, 1], normals[:, 0]], axis=1)
    normals /= np.maximum(np.hypot(*normals.T), 1e-9)[:, None]
    x = inner[:-1, :1] + normals[:, :1] * u
    y = inner[:-1, 1:] + normals[:, 1:] * u
    p, _ = sampler.across(x, y)
    centre = np.zeros(len(p))
    half_width = float(np.nanmedian(half_widths(u, p, centre))) if len(p) else np.nan
    plateau = float(np.median(p[:, len(u) // 2])) if len(p) else 0.0
    s = np.arange(-TIP_BACK_PX, reach + 1e-9, SAMPLE_PX)
    axis = points[-1] + np.outer(s, t) + np.outer(0.5 * kappa * s * s, n)
    background = 0.0
    if sampler.roadmap is None:
        side = np.concatenate([axis + reach * n, axis - reach * n])
        background = float(np.median(sampler.raw(side[:, 0], side[:, 1])[0]))
    along = sampler.along(axis[:, 0], axis[:, 1], background)
    inside = int(np.argmax(np.where(s <= 0, along, -np.inf)))  # on the wire, before the end
    below = (along < 0.5 * plateau) & (np.arange(len(s)) > inside)
    if not np.isfinite(half_width) or plateau <= 0 or not below.any():
        return None
    i = int(np.argmax(below))
    drop = max(along[i - 1] - along[i], 1e-9)
    ext = s[i - 1] + SAMPLE_PX * (along[i - 1] - 0.5 * plateau) / drop - half_width
    return points[-1] + ext * t + 0.5 * kappa * ext * ext * n


def _follow(sampler: Sampler, pos: np.ndarray, t: np.ndarray, params: SegmentationParams,
            u: np.ndarray, max_length_px: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Centroids (n, 2) from pos along the wire heading t, up to max_length_px or until more
    than max_gap_steps windows find no wire; and the last tangent and curvature."""
    h = params.window_half_px
    chunks = [pos[None, :]]
    recent = chunks[0]
    kappa, missed, batch, total = 0.0, 0, BATCH, 1
    while missed <= params.max_gap_steps and total * params.step_px < max_length_px:
        s = (missed + 1 + np.arange(batch)) * params.step_px
        centres, normals, x, y = _windows(pos, t, kappa, s, u)
        p, on = sampler.across(x, y)
        first, last, found = nearest_runs(on)
        run = (last - first + 1) * SAMPLE_PX
        c = centroids(u, p, 0.5 * (u[first] + u[last]), 0.5 * run + 1.0)
        ok = (found & (run >= params.min_run_px) & (np.abs(c) < h - 2.0)).tolist()
        far = (np.abs(c) > 0.25 * h).tolist()  # drifting off-centre: renew the prediction
        keep: list[int] = []
        for j in range(batch):
            if not ok[j]:
                missed += 1
                if missed > params.max_gap_steps:
                    break
                continue
            keep.append(j)
            missed = 0
            if far[j]:
                break
        drift = bool(keep) and far[keep[-1]]
        batch = max(batch // 2, MIN_BATCH) if drift else min(batch * 2, MAX_BATCH)
        if keep:
            new = centres[keep] + c[keep, None] * normals[keep]
            chunks.append(new)
            total += len(keep)
            recent = np.vstack([recent, new])[-FIT_POINTS:]
            pos, t, kappa = _fit(recent, t)
    return np.vstack(chunks), t, kappa


def _arc_at(points: np.ndarray, s: np.ndarray, q: np.ndarray) -> float:
    """Arc length of the point of the polyline (points (n, 2), arc lengths s) nearest q."""
    a, b = points[:-1], points[1:]
    d = b - a
    t = np.clip(np.einsum("ij,ij->i", q - a, d) / np.maximum(np.einsum("ij,ij->i", d, d),
                                                              1e-12), 0.0, 1.0)
    near = a + t[:, None] * d
    i = int(np.argmin(np.hypot(*(near - q).T)))
    return float(s[i] + t[i] * (s[i + 1] - s[i]))


def _point_at(points: np.ndarray, s: np.ndarray, s_at: np.ndarray) -> np.ndarray:
    """Points (k, 2) of the polyline (points (n, 2), arc lengths s) at arc lengths s_at."""
    return np.column_stack([np.interp(s_at, s, points[:, 0]), np.interp(s_at, s, points[:, 1])])


def smooth_resample(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed (cubic Savitzky-Golay over SMOOTH_PX) polyline (n, 2) resampled every
    SPACING_PX, and its arc length s (n,) integrated along the smoothed curve."""
    keep = np.concatenate([[True], np.hypot(*np.diff(raw, axis=0).T) > 1e-6])
    raw = raw[keep]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(raw, axis=0).T))])
    if len(raw) < 2 or s[-1] < 2 * SPACING_PX:
        return raw, s
    su = np.linspace(0.0, s[-1], int(np.ceil(s[-1] / SPACING_PX)) + 1)
    dense = np.stack([np.interp(su, s, raw[:, 0]), np.interp(su, s, raw[:, 1])], axis=1)
    win = min(SMOOTH_PX, len(dense) - (1 - len(dense) % 2))
    if win >= 5:
        dense = savgol_filter(dense, win, 3, axis=0, mode="interp")
    s2 = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(dense, axis=0).T))])
    su = np.arange(0.0, s2[-1], SPACING_PX)
    if s2[-1] - su[-1] > 0.05 * SPACING_PX:
        su = np.append(su, s2[-1])
    points = np.stack([np.interp(su, s2, dense[:, 0]), np.interp(su, s2, dense[:, 1])], axis=1)
    return points, su


def _start(sampler: Sampler, base: np.ndarray, params: SegmentationParams,
           hint: np.ndarray | None, u: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The wire's centre nearest the base and the unit direction to track, or None."""
    directions = _circle_directions(sampler, base, params.window_half_px, params.min_run_px)
    if not directions:
        return None
    t = _choose(directions, base, sampler.frame.shape, hint)
    _, normals, x, y = _windows(base, t, 0.0, np.zeros(1), u)
    p, on = sampler.across(x, y)
    first, last, found = nearest_runs(on)
    run = (last - first + 1) * SAMPLE_PX
    if not found[0] or run[0] < params.min_run_px:
        return None
    c = centroids(u, p, 0.5 * (u[first] + u[last]), 0.5 * run + 1.0)
    return base + c[0] * normals[0], t


def track_centerline(frame_blurred: np.ndarray, mask: np.ndarray | float, base_px: np.ndarray,
                     params: SegmentationParams, direction_hint: np.ndarray | None = None, *,
                     roadmap_blurred: np.ndarray | None = None) -> Centerline:
    """Centerline (px) from the wire point nearest base_px (2,) [x, y] to the tip, in a
    blurred frame (H, W) uint8. mask: its wire mask (H, W) uint8, or a contrast level (a lazy
    mask: the wire is where the sampled contrast, see wire.contrast_image, exceeds it).
    The wire passes through the base; the part tracked heads along direction_hint (2,) when
    given, else away from the nearest image border. roadmap_blurred (H, W) uint8: the empty
    vessel, subtracted around the wire."""
    dark = params.wire_polarity == "dark"
    if isinstance(mask, np.ndarray):
        sampler = Sampler(frame_blurred, roadmap_blurred, dark, mask)
    else:
        sampler = Sampler(frame_blurred, roadmap_blurred, dark, None, float(mask))
    h = params.window_half_px
    u = np.arange(-h, h + 1e-9, SAMPLE_PX)
    start = _start(sampler, np.asarray(base_px, dtype=np.float64), params, direction_hint, u)
    if start is None:
        return not_found()
    pos, t = start
    raw, t, kappa = _follow(sampler, pos, t, params, u, MAX_LENGTH_PX)
    if len(raw) > 3:
        tip = _tip(sampler, raw, t, kappa, u, h)
        if tip is not None:  # drop the last centroids at or beyond the tip
            tail = max(len(raw) - int(np.ceil((TIP_BACK_PX + h) / params.step_px)), 1)
            beyond = (raw[tail:] - tip) @ t > -0.5 * params.step_px
            raw = np.vstack([raw[:tail], raw[tail:][~beyond], tip])
    # the wire behind the base too (towards the sheath), when it is there: the base tangent
    # is then a fit's interior derivative, not its noisy end
    back, _, _ = _follow(sampler, pos, -start[1], params, u, PROXIMAL_PX)
    if len(back) > 1 and (back.shape[0] - 1) * params.step_px >= 0.5 * PROXIMAL_PX:
        both = np.vstack([back[:0:-1], raw])
        points, s_both = smooth_resample(both)
        s0 = _arc_at(points, s_both, raw[0])
        # resampled from the base both ways: uniform steps in s from 0 (the last one shorter)
        ahead = np.arange(0.0, s_both[-1] - s0, SPACING_PX)
        if s_both[-1] - s0 - ahead[-1] > 0.05 * SPACING_PX:
            ahead = np.append(ahead, s_both[-1] - s0)
        forward = _point_at(points, s_both, s0 + ahead)
        behind = _point_at(points, s_both, s0 - np.arange(SPACING_PX, s0 + 1e-9, SPACING_PX))
        s_fwd = ahead  # along the smoothed curve, as smooth_resample's
        return Centerline(forward, s_fwd, found=True, proximal_px=behind.reshape(-1, 2))
    points_px, s_px = smooth_resample(raw)
    return Centerline(points_px, s_px, found=True)

"""A fixed camera over a transparent phantom: fast synthetic frames for the digital twin.

Same look as :mod:`render` (RenderStyle: gray levels, sub-pixel edges, Gaussian optical blur,
the fixed illumination field, Gaussian sensor noise), but the static scene (lumen, blur,
illumination) is computed once per camera, and a frame only touches a band of pixels around
the wire. The lumen drawn is the one the physics uses: the wall of the phantom's smoothed
distance field that the simulated wire meets (`distance_grid.WireWall`), not the sharp
outline, whose ostium corners lie ~0.2 mm off it. The wire is drawn already blurred: its
profile across the centerline (a box of the wire width, times the pixel box, convolved with
the blur Gaussian) is tabulated against the exact distance of each band pixel to the
polyline, and composited over the blurred scene.

Pixel frame: pixel (row i, col j) has its centre at origin_mm + (j, i) * mm_per_px; pixel
coordinates [x, y] = [col, row].
"""

from __future__ import annotations

import cv2
import numpy as np

from .distance_grid import phantom_grid, wire_wall
from .phantom import Phantom
from .render import RenderStyle, _illumination, densify

_LUT_STEP = 1.0 / 128.0  # px, distance resolution of the wire profile table
_MAX_SEG_PX = 12.0  # wire polyline segments are split to at most this length
_TIP_STEP = 0.125  # px, grid of the wire-end table
# Sensor noise: drawing 2 M Gaussian values takes longer than the rest of a frame, so each
# camera draws a pool of NOISE_POOL_FRAMES frames' worth once and every frame takes a window of
# it at a random offset: each pixel's noise is still N(0, sigma) and independent of its
# neighbours', and two frames' windows are shifted copies that share no pixel's value (unless
# the offsets coincide, one chance in millions).
NOISE_POOL_FRAMES = 3
_NOISE_POOL_SEED = 0x5EED


def wire_profile(width_px: float, blur_sigma_px: float, half_px: float) -> np.ndarray:
    """Wire coverage (k,) float32 at distances d = k * _LUT_STEP (px) from its centerline,
    d in [0, half_px]: box(width) * box(1 px pixel) convolved with a Gaussian of blur_sigma."""
    d = np.arange(0.0, half_px + 2 * _LUT_STEP, _LUT_STEP)
    trapezoid = np.clip(0.5 * width_px + 0.5 - np.abs(d), 0.0, 1.0)  # box(width) (*) box(1)
    if blur_sigma_px <= 0:
        return trapezoid.astype(np.float32)
    x = np.arange(-half_px - 6 * blur_sigma_px, half_px + 6 * blur_sigma_px, _LUT_STEP / 4)
    box = np.clip(0.5 * width_px + 0.5 - np.abs(x), 0.0, 1.0)
    g = np.exp(-0.5 * ((d[:, None] - x[None, :]) / blur_sigma_px) ** 2)
    return ((g * box).sum(1) / g.sum(1)).astype(np.float32)


def _blur_kernel(blur_sigma_px: float) -> np.ndarray:
    """1D filter (k,) on the _TIP_STEP grid: the 1 px pixel box convolved with the blur."""
    m = round(1.0 / _TIP_STEP)
    box = np.r_[0.5, np.ones(m - 1), 0.5] / m  # trapezoid rule over [-0.5, 0.5] px
    if blur_sigma_px <= 0:
        return box
    x = np.arange(-np.ceil(5 * blur_sigma_px / _TIP_STEP), np.ceil(5 * blur_sigma_px / _TIP_STEP)
                  + 1) * _TIP_STEP
    g = np.exp(-0.5 * (x / blur_sigma_px) ** 2)
    return np.convolve(box, g / g.sum())


def tip_profile(width_px: float, blur_sigma_px: float, half_px: float) -> np.ndarray:
    """Coverage (k, k) float32 by the blurred free end of a straight wire, on a _TIP_STEP grid of
    (v, u) in [-half_px, half_px]^2 (px): the end at u = v = 0, the wire along -u, round cap."""
    kernel = _blur_kernel(blur_sigma_px)
    pad = len(kernel) // 2
    c = np.arange(-round(half_px / _TIP_STEP) - pad, round(half_px / _TIP_STEP) + pad + 1)
    grid = c * _TIP_STEP
    u, v = grid[None, :], grid[:, None]
    to_axis = np.where(u < 0, np.abs(v), np.hypot(u, v))  # distance to the ray u <= 0, v = 0
    shape = np.clip(0.5 - (to_axis - 0.5 * width_px) / _TIP_STEP, 0.0, 1.0).astype(np.float32)
    k = kernel.astype(np.float32)
    out = cv2.sepFilter2D(shape, cv2.CV_32F, k, k, borderType=cv2.BORDER_REPLICATE)
    return np.ascontiguousarray(out[pad:-pad, pad:-pad])


class PhantomCamera:
    """Camera over a phantom: roadmap(rng) and frame(wire_mm, rng) give (H, W) uint8 images.
    wire_radius_mm: the simulated wire's, whose contacts the lumen edge is drawn at."""

    def __init__(self, phantom: Phantom, mm_per_px: float = 0.2,
                 size_px: tuple[int, int] = (1080, 1920),
                 origin_mm: tuple[float, float] = (0.0, 0.0),
                 style: RenderStyle | None = None, wire_radius_mm: float = 0.0) -> None:
        if mm_per_px <= 0:
            raise ValueError(f"mm_per_px must be > 0, got {mm_per_px}")
        self.phantom = phantom
        self.wire_radius_mm = float(wire_radius_mm)
        self.mm_per_px = float(mm_per_px)
        self.shape = (int(size_px[0]), int(size_px[1]))
        self.origin_mm = np.asarray(origin_mm, dtype=np.float64).reshape(2)
        self.style = style or RenderStyle(size_px=self.shape)
        self.cover = self._lumen_cover()
        s = self.style
        scene: np.ndarray = np.float32(s.background_gray) + np.float32(
            s.lumen_gray - s.background_gray) * self.cover
        if s.blur_sigma_px > 0:
            scene = cv2.GaussianBlur(scene, (0, 0), s.blur_sigma_px)
        gain = (_illumination(self.shape, float(s.illumination), float(s.illumination_angle_deg))
                if s.illumination else np.ones(self.shape, np.float32))
        self.static = np.ascontiguousarray(scene * gain, dtype=np.float32)  # (H, W) gray
        # a fully covered pixel becomes gain * wire_gray: frame = static + c * toward_wire
        self._toward_wire = (np.float32(s.wire_gray) * gain - self.static).ravel()
        self._half = 0.5 * s.wire_width_px + 0.5 + 4.0 * max(s.blur_sigma_px, 0.0)
        self._lut = wire_profile(s.wire_width_px, s.blur_sigma_px, self._half)
        self._tip = tip_profile(s.wire_width_px, s.blur_sigma_px, self._half)
        self._cov = np.zeros(self.shape[0] * self.shape[1], np.float32)  # kept all zero
        self._noise_pool: np.ndarray | None = None  # made at the first noisy frame

    # --- coordinates ------------------------------------------------------------------------
    def mm_to_px(self, points_mm: np.ndarray) -> np.ndarray:
        """(n, 2) phantom mm -> (n, 2) pixel [x, y] (px)."""
        return (np.asarray(points_mm, dtype=np.float64) - self.origin_mm) / self.mm_per_px

    def px_to_mm(self, points_px: np.ndarray) -> np.ndarray:
        """(n, 2) pixel [x, y] (px) -> (n, 2) phantom mm."""
        return np.asarray(points_px, dtype=np.float64) * self.mm_per_px + self.origin_mm

    # --- static scene -----------------------------------------------------------------------
    def _lumen_cover(self) -> np.ndarray:
        """Lumen fraction (H, W) float32 of each pixel: 0.5 - signed distance (px) of its centre
        to the wall, clipped to [0, 1]. The wall is the physics' (`phantom_grid`, its corners
        rounded as the wire feels them): where a wire of wire_radius_mm is stopped (0: the zero
        level set), so that a wire the physics presses against it is drawn touching it."""
        grid = phantom_grid(self.phantom)
        sd_mm = grid.raster(self.mm_per_px, self.shape,
                            (float(self.origin_mm[0]), float(self.origin_mm[1])))
        # the edge band: half a pixel, a grid cell (the raster's 1/32-cell weights) and the
        # radius (the met wall's standoff at corners is a fraction of it)
        half = 0.5 * self.mm_per_px + grid.step_mm + self.wire_radius_mm
        rows, cols = np.nonzero(np.abs(sd_mm) < half)
        wall = wire_wall(self.phantom, self.wire_radius_mm)
        sd_mm[rows, cols] = wall.distance(self.px_to_mm(np.column_stack([cols, rows])))
        return np.clip(np.float32(0.5) - sd_mm / np.float32(self.mm_per_px), 0.0, 1.0)

    # --- frames -----------------------------------------------------------------------------
    def _wire_band(self, wire_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat pixel indices (k,) near the wire (with repeats) and their coverage (k,) by the
        blurred wire, from each pixel's exact distance to the nearest polyline segment."""
        h, w = self.shape
        p = densify(wire_px, _MAX_SEG_PX)
        a, b = p[:-1], p[1:]
        lo = np.floor(np.minimum(a, b) - self._half).astype(np.int64)
        hi = np.ceil(np.maximum(a, b) + self._half).astype(np.int64)
        keep = (hi[:, 0] >= 0) & (hi[:, 1] >= 0) & (lo[:, 0] < w) & (lo[:, 1] < h)
        a, b, lo, hi = a[keep], b[keep], lo[keep], hi[keep]
        if not len(a):
            return np.zeros(0, np.int64), np.zeros(0, np.float32)
        n = int((hi - lo).max()) + 1  # window side (px), the same for every segment
        step = np.arange(n)
        xs = lo[:, 0, None, None] + step[None, None, :]  # (m, 1, n)
        ys = lo[:, 1, None, None] + step[None, :, None]  # (m, n, 1)
        ab = (b - a).astype(np.float32)
        ax = (xs - a[:, 0, None, None]).astype(np.float32)
        ay = (ys - a[:, 1, None, None]).astype(np.float32)
        abx, aby = ab[:, 0, None, None], ab[:, 1, None, None]
        t = np.clip((ax * abx + ay * aby) / np.maximum(abx * abx + aby * aby, 1e-12), 0.0, 1.0)
        d = np.hypot(ax - t * abx, ay - t * aby)
        k = np.minimum(d * np.float32(1.0 / _LUT_STEP) + np.float32(0.5),
                       len(self._lut) - 1).astype(np.int32)
        c = self._lut[k]
        c[d > self._half] = 0.0
        inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
        c *= inside
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])  # (len(p),)
        first, last = arc[:-1][keep], arc[1:][keep]  # arc length at each window's segment
        for end, near in ((0, first < 2 * self._half), (-1, arc[-1] - last < 2 * self._half)):
            self._round_end(p, end, near, xs, ys, c)
        idx = np.clip(ys, 0, h - 1) * w + np.clip(xs, 0, w - 1)
        return idx.ravel(), c.ravel()

    def _round_end(self, p: np.ndarray, end: int, near: np.ndarray, xs: np.ndarray,
                   ys: np.ndarray, c: np.ndarray) -> None:
        """Coverage c (m, n, n) of the windows near (m,) bool to the free wire end p[end] capped
        by the blurred round end (in place): the distance profile alone overshoots past it."""
        step = 1 if end == 0 else -1
        e = p[end]
        j = end + step
        while j + step not in (len(p), -len(p) - 1) and np.hypot(*(e - p[j])) < 1e-6:
            j += step
        t = e - p[j]
        if not near.any() or np.hypot(*t) < 1e-9:
            return
        t = t / np.hypot(*t)
        dx = (xs[near] - e[0]).astype(np.float32)
        dy = (ys[near] - e[1]).astype(np.float32)
        u = dx * np.float32(t[0]) + dy * np.float32(t[1])
        v = dy * np.float32(t[0]) - dx * np.float32(t[1])
        u, v = np.broadcast_arrays(u, v)
        k = c.shape[-1]
        centre = np.float32(0.5 * (len(self._tip) - 1))
        mx = (u / np.float32(_TIP_STEP) + centre).reshape(-1, k)
        my = (v / np.float32(_TIP_STEP) + centre).reshape(-1, k)
        cap = cv2.remap(self._tip, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0.0).reshape(u.shape)
        behind = u < -self._half  # the end no longer matters there
        cap[behind] = 1.0
        c[near] = np.minimum(c[near], cap)

    def clean(self, wire_mm: np.ndarray | None) -> np.ndarray:
        """Noise-free frame (H, W) float32 gray with the wire (n, 2) mm polyline (or None)."""
        img = self.static.copy()
        if wire_mm is not None and len(wire_mm) >= 2:
            idx, c = self._wire_band(self.mm_to_px(wire_mm))
            cov = np.zeros(img.size, np.float32)
            np.maximum.at(cov, idx, c)
            flat = img.reshape(-1)
            flat[idx] = flat[idx] + cov[idx] * self._toward_wire[idx]
        return img

    def _noise_field(self, rng: np.random.Generator | None) -> np.ndarray:
        """This frame's sensor noise (H, W) float32: a window of the camera's Gaussian pool at
        an offset drawn from rng (all zeros for a noise-free style)."""
        size = self.shape[0] * self.shape[1]
        sigma = float(self.style.noise_sigma)
        if sigma <= 0:
            return np.zeros(self.shape, np.float32)
        if rng is None:
            raise ValueError("a noisy style needs an rng")
        if self._noise_pool is None:
            self._noise_pool = np.empty(NOISE_POOL_FRAMES * size, np.float32)
            cv2.setRNGSeed(_NOISE_POOL_SEED)
            cv2.randn(self._noise_pool, 0.0, sigma)  # type: ignore[call-overload]
        offset = int(rng.integers(0, len(self._noise_pool) - size + 1))
        return self._noise_pool[offset:offset + size].reshape(self.shape)

    def roadmap(self, rng: np.random.Generator | None) -> np.ndarray:
        """The empty phantom (H, W) uint8: static scene plus sensor noise."""
        return cv2.add(self.static, self._noise_field(rng), dtype=cv2.CV_8U)

    def frame(self, wire_mm: np.ndarray | None, rng: np.random.Generator | None) -> np.ndarray:
        """A camera frame (H, W) uint8 with the wire (n, 2) mm polyline (or None) and noise.
        rng may be None when style.noise_sigma is 0. Returns a new array."""
        noise = self._noise_field(rng)
        out = cv2.add(self.static, noise, dtype=cv2.CV_8U)
        if wire_mm is not None and len(wire_mm) >= 2:
            idx, c = self._wire_band(self.mm_to_px(wire_mm))
            np.maximum.at(self._cov, idx, c)
            cov = self._cov[idx]
            self._cov[idx] = 0.0
            # the band's pixels again, with the wire (cv2.add's float32 sum, rounded half to
            # even and saturated as it does; repeats write one value)
            gray = self.static.reshape(-1)[idx] + (noise.reshape(-1)[idx]
                                                   + cov * self._toward_wire[idx])
            out.reshape(-1)[idx] = np.clip(np.rint(gray), 0, 255)
        return out

"""A smooth signed-distance field of a phantom on a grid: values, normals and curvature by
bilinear interpolation, for the navigation physics' contact forces and their exact tangent.

The exact outline distance (`phantom.signed_distance`) has a normal that jumps at the corners
of branch ostia; a stiff penalty along it makes Newton stall there. Sampled on a 0.2 mm grid
and smoothed over a fraction of a millimetre, the field is flat-wall exact, rounds the ostium
corners, and has the Hessian the contact stiffness needs (the wall's curvature turns the
force as the wire slides).

The twin's wall is this field's everywhere: the physics pushes the wire off it, the camera
draws it and the service reports it (`WireWall`: where a wire of a given radius meets it), so
a wire drawn touching the wall is one the physics presses against it.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .grid_kernel import bilinear_fields
from .phantom import Phantom, lumen_mask, signed_distance, wall_polylines_mm
from .render import densify

_BAND_MM = 1.5  # cells this close to the wall get the exact distance
_WALL_TOL_MM = 1e-4  # points put on the wall are this close to the zero level set
_CHORD_TOL_MM = 0.005  # wall polylines are refined until no chord strays further from it
_SAMPLE_MM = 0.005  # spacing of a WireWall's samples of the wire centre's limit
_GAP_MM = 0.5  # outline runs ending closer than this are bridged along the wall


@dataclass(frozen=True)
class DistanceGrid:
    """origin_mm: the (x, y) of cell (0, 0); step_mm: cell size; fields (H, W) float32: signed
    distance (negative in the lumen), its gradient (outward normal) and Hessian."""

    origin_mm: np.ndarray
    step_mm: float
    sd: np.ndarray
    gx: np.ndarray
    gy: np.ndarray
    hxx: np.ndarray
    hxy: np.ndarray
    hyy: np.ndarray

    def _sampler(self, points_mm: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """field -> its bilinear interpolation (k,) at the points (k, 2) mm."""
        p = (np.asarray(points_mm, dtype=float).reshape(-1, 2) - self.origin_mm) / self.step_mm
        coords = np.vstack([p[:, 1], p[:, 0]])
        return lambda field: ndimage.map_coordinates(field, coords, order=1, mode="nearest")

    def query(self, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distance (k,), unit outward normals (k, 2) and Hessians (k, 2, 2): the six
        fields' bilinear values in one compiled pass (grid_kernel; the same values as
        map_coordinates, which `distance` uses)."""
        points = np.ascontiguousarray(points_mm, dtype=float).reshape(-1, 2)
        values = np.empty((6, len(points)), dtype=np.float32)
        bilinear_fields(self.stacked, float(self.origin_mm[0]), float(self.origin_mm[1]),
                        float(self.step_mm), points, values)
        sd, gx, gy, hxx, hxy, hyy = values
        norm = np.maximum(np.hypot(gx, gy), 1e-9)
        hessian = np.empty((len(gx), 2, 2))
        hessian[:, 0, 0] = hxx
        hessian[:, 0, 1] = hessian[:, 1, 0] = hxy
        hessian[:, 1, 1] = hyy
        return sd, np.column_stack([gx / norm, gy / norm]), hessian

    @cached_property
    def stacked(self) -> np.ndarray:
        """The six fields as one (6, H, W) float32 array, in query's order."""
        return np.stack([self.sd, self.gx, self.gy, self.hxx, self.hxy, self.hyy])

    def distance(self, points_mm: np.ndarray) -> np.ndarray:
        """Signed distance (k,) mm at points (k, 2) mm, exactly as `query` gives it."""
        return self._sampler(points_mm)(self.sd)

    def raster(self, mm_per_px: float, size_px: tuple[int, int],
               origin_mm: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """Signed distance (H, W) float32 mm at the centres of pixels (row i, col j) at
        origin_mm + (j, i) * mm_per_px: bilinear as `distance`, but with cv2's 1/32-cell
        weights (fast over a whole image, to find the few pixels worth an exact look)."""
        scale = mm_per_px / self.step_mm
        shift = (np.asarray(origin_mm, dtype=float) - self.origin_mm) / self.step_mm
        warp = np.array([[scale, 0.0, shift[0]], [0.0, scale, shift[1]]])
        h, w = (int(s) for s in size_px)
        return cv2.warpAffine(self.sd, warp, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)

    def to_level(self, points_mm: np.ndarray, level_mm: float = 0.0,
                 iterations: int = 20) -> np.ndarray:
        """The points (k, 2) mm moved onto the level set sd = level_mm (Newton along the
        gradient)."""
        p = np.array(points_mm, dtype=float).reshape(-1, 2)
        for _ in range(iterations):
            at = self._sampler(p)
            off = at(self.sd).astype(float) - level_mm
            if np.abs(off).max(initial=0.0) < _WALL_TOL_MM:
                break
            g = np.column_stack([at(self.gx), at(self.gy)]).astype(float)
            p -= (off / np.maximum((g * g).sum(1), 1e-6))[:, None] * g
        return p

    def normal(self, points_mm: np.ndarray) -> np.ndarray:
        """Unit outward normals (k, 2) at points (k, 2) mm: the normalised gradient."""
        at = self._sampler(points_mm)
        g = np.column_stack([at(self.gx), at(self.gy)]).astype(float)
        return g / np.maximum(np.hypot(*g.T), 1e-9)[:, None]


def distance_grid(phantom: Phantom, step_mm: float = 0.2, smooth_mm: float = 0.3,
                  margin_mm: float = 10.0) -> DistanceGrid:
    """Sample the phantom's signed distance (exact within _BAND_MM of the wall, distance
    transform further out), smooth it, and differentiate it."""
    points = np.vstack([v.centerline_mm for v in phantom.vessels])
    radii = np.concatenate([v.radius_mm for v in phantom.vessels])
    low = points.min(axis=0) - radii.max() - margin_mm
    high = points.max(axis=0) + radii.max() + margin_mm
    width, height = (np.ceil((high - low) / step_mm)).astype(int) + 1
    mask = lumen_mask(phantom, step_mm, (int(height), int(width)), origin_mm=tuple(low))
    inside = cv2.distanceTransform((mask > 0).astype(np.uint8), cv2.DIST_L2, 5)
    outside = cv2.distanceTransform((mask == 0).astype(np.uint8), cv2.DIST_L2, 5)
    sd = (outside - inside).astype(np.float64) * step_mm
    band = np.abs(sd) < _BAND_MM
    rows, cols = np.nonzero(band)
    exact, _ = signed_distance(phantom, low + np.column_stack([cols, rows]) * step_mm)
    sd[rows, cols] = exact
    sd = ndimage.gaussian_filter(sd, smooth_mm / step_mm)
    gy, gx = np.gradient(sd, step_mm)
    hxy, hxx = np.gradient(gx, step_mm)
    hyy, _ = np.gradient(gy, step_mm)
    f32 = np.float32
    return DistanceGrid(low, step_mm, sd.astype(f32), gx.astype(f32), gy.astype(f32),
                        hxx.astype(f32), hxy.astype(f32), hyy.astype(f32))


_GRIDS: weakref.WeakKeyDictionary[Phantom, DistanceGrid] = weakref.WeakKeyDictionary()


def phantom_grid(phantom: Phantom) -> DistanceGrid:
    """The phantom's distance field with the defaults, built once per phantom (a few seconds)
    and shared by the physics, the camera and the reported walls."""
    grid = _GRIDS.get(phantom)
    if grid is None:
        grid = _GRIDS[phantom] = distance_grid(phantom)
    return grid


def _refined(run: np.ndarray, onto: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """The polyline run (m, 2) mm moved onto a wall by onto(points), with points added until
    every chord is within _CHORD_TOL_MM of it (where the smoothing rounds a corner)."""
    p = onto(run)
    for _ in range(8):
        chord = 0.5 * (p[:-1] + p[1:])
        mid = onto(chord)
        far = np.flatnonzero(np.hypot(*(mid - chord).T) > _CHORD_TOL_MM)
        if not len(far):
            break
        p = np.insert(p, far + 1, mid[far], axis=0)
    return p[np.r_[True, np.any(p[1:] != p[:-1], axis=1)]]


def _bridges(runs: list[np.ndarray], onto: Callable[[np.ndarray], np.ndarray]
             ) -> list[np.ndarray]:
    """Polylines onto the wall over the gaps between run ends closer than _GAP_MM (the sharp
    outline's notches where two tubes overlap, which the smoothing fills)."""
    ends = np.vstack([r[[0, -1]] for r in runs])
    gap = np.hypot(*(ends[:, None, :] - ends[None, :, :]).transpose(2, 0, 1))
    i, j = np.nonzero(np.triu((gap < _GAP_MM) & (gap > 0.0), 1))
    return [_refined(np.vstack([ends[a], ends[b]]), onto) for a, b in zip(i, j, strict=True)]


class WireWall:
    """The wall a wire of radius_mm meets in a phantom's field (`phantom_grid`): the boundary
    of the union of discs of that radius centred where the physics lets the wire's centre go
    (sd <= -radius), i.e. where the wire's surface is when the penalty stops it. Along a wall
    that is the field's zero level set; at a rounded corner, where the smoothed field is no
    true distance (|grad| down to ~0.8), it stands up to ~0.12 mm into the lumen of it (a
    wire pressed there does not reach the zero set). Radius 0: the zero level set itself.

    centres_mm: (k, 2) samples of the level set sd = -radius every ~_SAMPLE_MM;
    polylines_mm: the wall as the outline runs of `phantom.wall_polylines_mm`, moved onto it."""

    def __init__(self, phantom: Phantom, radius_mm: float = 0.0) -> None:
        self.grid = grid = phantom_grid(phantom)
        self.radius_mm = r = float(radius_mm)
        zero = [_refined(run, grid.to_level) for run in wall_polylines_mm(phantom)]
        dense = np.vstack([densify(z, _SAMPLE_MM) for z in zero + _bridges(zero, grid.to_level)])
        self.centres_mm = grid.to_level(dense - r * grid.normal(dense), -r)
        self._tree = cKDTree(self.centres_mm)
        self.polylines_mm = [_refined(z, self.project) for z in zero]

    def distance(self, points_mm: np.ndarray) -> np.ndarray:
        """Signed distance (k,) mm of points (k, 2) to this wall, negative in the lumen (exact
        up to the centres' sampling: < 0.003 mm)."""
        p = np.asarray(points_mm, dtype=float).reshape(-1, 2)
        d, _ = self._tree.query(p)
        inside = self.grid.distance(p) <= -self.radius_mm  # a place for the wire's centre
        return np.where(inside, -d, d) - self.radius_mm

    def project(self, points_mm: np.ndarray, iterations: int = 3) -> np.ndarray:
        """The points (k, 2) near the wall moved onto it: radius_mm from the nearest centre."""
        p = np.array(points_mm, dtype=float).reshape(-1, 2)
        for _ in range(iterations):
            _, i = self._tree.query(p)
            c = self.centres_mm[i]
            away = p - c
            p = c + self.radius_mm * away / np.maximum(np.hypot(*away.T), 1e-12)[:, None]
        return p


_WALLS: weakref.WeakKeyDictionary[Phantom, dict[float, WireWall]] = weakref.WeakKeyDictionary()


def wire_wall(phantom: Phantom, radius_mm: float = 0.0) -> WireWall:
    """The phantom's wall for a wire of radius_mm, built once per phantom and radius."""
    walls = _WALLS.setdefault(phantom, {})
    key = float(radius_mm)
    if key not in walls:
        walls[key] = WireWall(phantom, key)
    return walls[key]


def smooth_wall_polylines_mm(phantom: Phantom, wire_radius_mm: float = 0.0
                             ) -> list[np.ndarray]:
    """The wall the physics sees, as polylines (each (m, 2) mm): the outline runs of
    `phantom.wall_polylines_mm` moved onto the wall a wire of that radius meets (`WireWall`;
    0: the zero level set of `phantom_grid`)."""
    return [p.copy() for p in wire_wall(phantom, wire_radius_mm).polylines_mm]

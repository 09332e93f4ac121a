"""2D vessel phantoms in the camera plane (x right, y down, mm): vessels as centerlines with
radii, the lumen as the union of the discs swept along them, and the geometry queries the
navigation simulator and the renderer use (walls, mask, outline, signed distance).

The outline is exact up to the 0.5 mm centerline sampling: each vessel's offset walls and end
caps, minus the parts strictly inside another vessel, with the cut points refined by bisection.
The named phantoms live in `phantom_library` (`get_phantom`, `PHANTOMS`), which builds on this
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..errors import LumenForceError

_EPS_MM = 0.01  # tolerance on "strictly inside another vessel" (shared walls of overlaps)
_CHUNK = 2_000_000  # point-segment pairs per vectorised block


class PhantomError(LumenForceError, ValueError):
    """A phantom or vessel whose geometry is malformed."""


class UnknownPhantomError(PhantomError, KeyError):
    """A phantom name that is not in the library."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True, eq=False)
class Vessel:
    """centerline_mm: (n, 2) samples ~0.5 mm apart; radius_mm: (n,) lumen radius; parent: the
    vessel this one branches from (its first centerline point lies in the parent's lumen)."""

    name: str
    centerline_mm: np.ndarray
    radius_mm: np.ndarray
    parent: str | None = None

    def __post_init__(self) -> None:
        c = np.array(self.centerline_mm, dtype=np.float64)
        r = np.array(self.radius_mm, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != 2 or len(c) < 2:
            raise PhantomError(f"vessel {self.name!r}: centerline must be (n>=2, 2), got {c.shape}")
        if r.shape != (len(c),):
            raise PhantomError(f"vessel {self.name!r}: radius shape {r.shape} != ({len(c)},)")
        if not np.all(np.isfinite(c)) or not np.all(r > 0):
            raise PhantomError(f"vessel {self.name!r}: non-finite points or radius <= 0")
        if np.any(np.hypot(*np.diff(c, axis=0).T) < 1e-9):
            raise PhantomError(f"vessel {self.name!r}: repeated centerline points")
        c.flags.writeable = False
        r.flags.writeable = False
        object.__setattr__(self, "centerline_mm", c)
        object.__setattr__(self, "radius_mm", r)


@dataclass(frozen=True, eq=False)
class Phantom:
    """vessels in drawing order; the wire enters at access_point_mm (2,) inside access_vessel,
    heading along the unit vector access_direction (2,)."""

    name: str
    vessels: tuple[Vessel, ...]
    access_vessel: str
    access_point_mm: np.ndarray
    access_direction: np.ndarray

    def __post_init__(self) -> None:
        names = [v.name for v in self.vessels]
        if len(set(names)) != len(names):
            raise PhantomError(f"phantom {self.name!r}: duplicate vessel names {names}")
        for v in self.vessels:
            if v.parent is not None and v.parent not in names:
                raise PhantomError(f"phantom {self.name!r}: {v.name!r} has unknown parent "
                                   f"{v.parent!r}")
        if self.access_vessel not in names:
            raise PhantomError(f"phantom {self.name!r}: unknown access vessel "
                               f"{self.access_vessel!r}")
        p = np.array(self.access_point_mm, dtype=np.float64).reshape(2)
        d = np.array(self.access_direction, dtype=np.float64).reshape(2)
        if abs(np.hypot(*d) - 1.0) > 1e-6:
            raise PhantomError(f"phantom {self.name!r}: access_direction is not a unit vector")
        p.flags.writeable = False
        d.flags.writeable = False
        object.__setattr__(self, "access_point_mm", p)
        object.__setattr__(self, "access_direction", d)

    def vessel(self, name: str) -> Vessel:
        """The vessel called name."""
        for v in self.vessels:
            if v.name == name:
                return v
        raise PhantomError(f"phantom {self.name!r} has no vessel {name!r}; "
                           f"vessels: {[v.name for v in self.vessels]}")


def _left_normals(c: np.ndarray) -> np.ndarray:
    t = np.gradient(c, axis=0)
    t /= np.hypot(*t.T)[:, None]
    return np.column_stack([t[:, 1], -t[:, 0]])


def walls_mm(vessel: Vessel) -> tuple[np.ndarray, np.ndarray]:
    """(left (n, 2), right (n, 2)) walls: the centerline offset by +-radius, left/right as seen
    on screen (y down) travelling along the centerline."""
    c, r = vessel.centerline_mm, vessel.radius_mm
    off = _left_normals(c) * r[:, None]
    return c + off, c - off


def _outline_polygon(vessel: Vessel, step_mm: float = 0.5) -> np.ndarray:
    """(m, 2) closed boundary of one swept tube: left wall, end cap, right wall back, start cap."""
    c, r = vessel.centerline_mm, vessel.radius_mm
    left, right = walls_mm(vessel)
    nl = _left_normals(c)

    def cap(i: int, a0: float) -> np.ndarray:  # half circle of angles a0..a0 + pi, ends excluded
        k = max(int(np.ceil(np.pi * r[i] / step_mm)), 4)
        a = a0 + np.linspace(0.0, np.pi, k + 1)[1:-1]
        return c[i] + r[i] * np.column_stack([np.cos(a), np.sin(a)])

    # the tangent is nl turned by +90 deg: the end cap runs from +nl via +t to -nl, the start
    # cap from -nl via -t to +nl
    base = np.arctan2(nl[:, 1], nl[:, 0])
    return np.vstack([left, cap(-1, base[-1]), right[::-1], cap(0, base[0] + np.pi)])


def _segments(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per point (k,) x segment (s,): clamped parameter t, and squared distance."""
    ab = b - a
    ap = points[:, None, :] - a[None, :, :]
    t = np.clip((ap * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return t, (d * d).sum(-1)


def _tube_sd(vessel: Vessel, points: np.ndarray) -> np.ndarray:
    """(k,) signed distance to one swept tube (linear radius per segment), negative inside."""
    c, r = vessel.centerline_mm, vessel.radius_mm
    out = np.empty(len(points))
    step = max(1, _CHUNK // (len(c) - 1))
    for i in range(0, len(points), step):
        t, d2 = _segments(points[i:i + step], c[:-1], c[1:])
        out[i:i + step] = (np.sqrt(d2) - (r[:-1] + t * (r[1:] - r[:-1]))).min(axis=1)
    return out


class _Geometry:
    """Cached outline of a phantom: wall runs, and their segments with outward normals."""

    def __init__(self, phantom: Phantom) -> None:
        self.runs: list[np.ndarray] = []
        normals = []
        for i, v in enumerate(phantom.vessels):
            poly = _outline_polygon(v)
            others = [(w, _EPS_MM if j < i else -_EPS_MM)
                      for j, w in enumerate(phantom.vessels) if j != i]

            def keep_margin(p: np.ndarray, others=others) -> np.ndarray:
                f = np.full(len(p), np.inf)
                for w, thr in others:
                    f = np.minimum(f, _tube_sd(w, p) - thr)
                return f

            keep = keep_margin(poly) >= 0.0
            x, y = poly.T
            ccw = np.sign(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
            for run in self._runs(poly, keep, keep_margin):
                self.runs.append(run)
                d = np.diff(run, axis=0)
                normals.append(ccw * np.column_stack([d[:, 1], -d[:, 0]]))
        if self.runs:
            self.a = np.vstack([r[:-1] for r in self.runs])
            self.b = np.vstack([r[1:] for r in self.runs])
            n = np.vstack(normals)
            self.n = n / np.hypot(*n.T)[:, None]
            self.tree = cKDTree(0.5 * (self.a + self.b))
            self.half = 0.5 * np.hypot(*(self.b - self.a).T).max()
        c = [v.centerline_mm for v in phantom.vessels]
        r = [v.radius_mm for v in phantom.vessels]
        self.ca = np.vstack([x[:-1] for x in c])
        self.cb = np.vstack([x[1:] for x in c])
        self.ra = np.concatenate([x[:-1] for x in r])
        self.rb = np.concatenate([x[1:] for x in r])
        self.ctree = cKDTree(0.5 * (self.ca + self.cb))
        self.creach = float(np.maximum(self.ra, self.rb).max()
                            + 0.5 * np.hypot(*(self.cb - self.ca).T).max())

    @staticmethod
    def _runs(poly: np.ndarray, keep: np.ndarray, margin) -> list[np.ndarray]:
        if keep.all():
            return [np.vstack([poly, poly[:1]])]
        m = len(poly)
        start = int(np.argmin(keep))  # a removed vertex: runs never wrap past it
        order = (np.arange(m) + start) % m
        runs, cur = [], []
        for k in [*order, order[0]]:
            if keep[k]:
                cur.append(k)
            elif cur:
                runs.append(cur)
                cur = []
        out = []
        for idx in runs:
            lo, hi = (idx[0] - 1) % m, (idx[-1] + 1) % m
            first = _bisect(poly[idx[0]], poly[lo], margin)
            last = _bisect(poly[idx[-1]], poly[hi], margin)
            out.append(np.vstack([first, poly[idx], last]))
        return out


def _bisect(p_keep: np.ndarray, p_cut: np.ndarray, margin, iterations: int = 30) -> np.ndarray:
    lo, hi = 0.0, 1.0  # margin >= 0 at lo, < 0 at hi
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if margin((p_keep + mid * (p_cut - p_keep))[None])[0] >= 0.0:
            lo = mid
        else:
            hi = mid
    return p_keep + lo * (p_cut - p_keep)


_CACHE: weakref.WeakKeyDictionary[Phantom, _Geometry] = weakref.WeakKeyDictionary()


def _geometry(phantom: Phantom) -> _Geometry:
    if phantom not in _CACHE:
        _CACHE[phantom] = _Geometry(phantom)
    return _CACHE[phantom]


def wall_polylines_mm(phantom: Phantom) -> list[np.ndarray]:
    """The outline of the union lumen as (m, 2) polylines (mm); open at every branch ostium."""
    return [r.copy() for r in _geometry(phantom).runs]


def _pairs(tree: cKDTree, points: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, ...]:
    """(point index, segment index) of every segment midpoint within radius (k,) of a point."""
    hits = tree.query_ball_point(points, radius)
    counts = np.array([len(h) for h in hits], dtype=np.intp)
    seg = np.concatenate([np.asarray(h, dtype=np.intp) for h in hits]) if counts.sum() else \
        np.zeros(0, dtype=np.intp)
    return np.repeat(np.arange(len(points)), counts), seg


def _pair_foot(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / (ab * ab).sum(1), 0.0, 1.0)
    return t, a + t[:, None] * ab


def inside_lumen(phantom: Phantom, points_mm: np.ndarray) -> np.ndarray:
    """(k,) bool: the points (k, 2) lie in the lumen of some vessel."""
    p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2)
    g = _geometry(phantom)
    pid, seg = _pairs(g.ctree, p, np.full(len(p), g.creach))
    t, foot = _pair_foot(p[pid], g.ca[seg], g.cb[seg])
    r = g.ra[seg] + t * (g.rb[seg] - g.ra[seg])
    hit = np.hypot(*(p[pid] - foot).T) < r
    inside = np.zeros(len(p), dtype=bool)
    inside[pid[hit]] = True
    return inside


def signed_distance(phantom: Phantom, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance_mm (k,), normal (k, 2)) for points (k, 2): distance to the lumen outline,
    negative inside the lumen, and the unit outward normal of the nearest wall (exact up to
    the 0.5 mm sampling of the walls)."""
    p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2)
    g = _geometry(phantom)
    d_mid = g.tree.query(p)[0]
    pid, seg = _pairs(g.tree, p, d_mid + g.half + 1e-9)
    _, foot = _pair_foot(p[pid], g.a[seg], g.b[seg])
    d2 = ((p[pid] - foot) ** 2).sum(1)
    order = np.lexsort((d2, pid))
    first = order[np.r_[True, pid[order][1:] != pid[order][:-1]]]
    j, foot = seg[first], foot[first]
    v = p - foot
    d = np.hypot(*v.T)
    n_seg = g.n[j]
    sign = np.where(inside_lumen(phantom, p), -1.0, 1.0)
    near = d < 1e-3  # on the wall: the side from the wall's own normal
    sign[near] = np.where((v[near] * n_seg[near]).sum(1) < 0.0, -1.0, 1.0)
    ok = d > 1e-9
    safe = np.where(ok, d, 1.0)[:, None]
    normal = np.where(ok[:, None], sign[:, None] * v / safe, n_seg)
    return sign * d, normal


def which_vessel(phantom: Phantom, point_mm: np.ndarray) -> str | None:
    """Name of the vessel whose lumen holds point_mm (2,) (the nearest centerline among those
    that do), or None outside the lumen."""
    p = np.asarray(point_mm, dtype=np.float64).reshape(1, 2)
    best, best_d = None, np.inf
    for v in phantom.vessels:
        if _tube_sd(v, p)[0] < 0.0:
            d = np.sqrt(_segments(p, v.centerline_mm[:-1], v.centerline_mm[1:])[1].min())
            if d < best_d:
                best, best_d = v.name, d
    return best


def closed_ends(phantom: Phantom) -> list[tuple[str, np.ndarray, float]]:
    """(vessel, end point (2,), radius) of every vessel end that opens into no other vessel:
    the capped ends of the branches and of the ascending aorta, where a wire can go no
    further. The access end of the access vessel does not count."""
    ends = []
    for v in phantom.vessels:
        end = v.centerline_mm[-1]
        others = [o for o in phantom.vessels if o is not v]
        if not any(_tube_sd(o, end[None, :])[0] < 0.0 for o in others):
            ends.append((v.name, end.copy(), float(v.radius_mm[-1])))
    return ends


def vessels_containing(phantom: Phantom, point_mm: np.ndarray) -> list[str]:
    """Names of every vessel whose lumen holds point_mm (2,): near an ostium, both the parent
    and the branch."""
    p = np.asarray(point_mm, dtype=np.float64).reshape(1, 2)
    return [v.name for v in phantom.vessels if _tube_sd(v, p)[0] < 0.0]


def lumen_mask(phantom: Phantom, mm_per_px: float, size_px: tuple[int, int] = (1080, 1920),
               origin_mm: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """uint8 (H, W): 255 where the pixel centre lies in the lumen. Pixel (row i, col j) has its
    centre at origin_mm + (j, i) * mm_per_px."""
    if mm_per_px <= 0:
        raise PhantomError(f"mm_per_px must be > 0, got {mm_per_px}")
    mask = np.zeros(tuple(int(s) for s in size_px), dtype=np.uint8)
    shift = 4
    polys = [np.round((_outline_polygon(v) - np.asarray(origin_mm)) / mm_per_px * (1 << shift))
             .astype(np.int32) for v in phantom.vessels]
    for poly in polys:
        cv2.fillPoly(mask, [poly], 255, lineType=cv2.LINE_8, shift=shift)
    # cv2 fills every pixel the outline touches: decide the pixels at the edge exactly
    kernel = np.ones((3, 3), np.uint8)
    rows, cols = np.nonzero(cv2.dilate(mask, kernel) != cv2.erode(mask, kernel))
    centres = np.asarray(origin_mm) + np.column_stack([cols, rows]) * mm_per_px
    mask[rows, cols] = np.where(inside_lumen(phantom, centres), 255, 0).astype(np.uint8)
    return mask


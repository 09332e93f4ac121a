"""The wall contact-force map: per bin of the vessel wall, the largest contact force seen.

Pure numpy. The wall is cut into bins about bin_mm long along each polyline (or, for a cloud
of boundary points, into bin_mm grid cells); a contact is credited to the bin whose centre is
nearest, if that is within max_distance_mm (a contact elsewhere is not on this wall and is
counted as rejected). Units: mm, N.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from lumenforce.errors import FieldError


def _resample(polyline: np.ndarray, bin_mm: float) -> np.ndarray:
    """Bin centres (k, 2) every ~bin_mm along one polyline (n, 2); a single point is one bin."""
    p = np.asarray(polyline, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    if arc[-1] <= 0.0:
        return p[:1].copy()
    n = max(1, math.ceil(arc[-1] / bin_mm))
    mid = (np.arange(n) + 0.5) * (arc[-1] / n)
    return np.column_stack([np.interp(mid, arc, p[:, 0]), np.interp(mid, arc, p[:, 1])])


class WallForceMap:
    """Accumulates the maximal contact force per wall bin.

    wall_polylines_mm: the wall as polylines (each (n, 2) mm); bin_mm: bin length (mm);
    max_distance_mm: contacts farther than this from every bin centre are rejected.
    """

    def __init__(self, wall_polylines_mm: Sequence[np.ndarray], bin_mm: float = 1.0,
                 max_distance_mm: float = 5.0) -> None:
        if not math.isfinite(bin_mm) or bin_mm <= 0:
            raise FieldError("bin_mm", f"must be a finite number > 0, got {bin_mm!r}")
        if not math.isfinite(max_distance_mm) or max_distance_mm <= 0:
            raise FieldError("max_distance_mm", f"must be > 0, got {max_distance_mm!r}")
        parts = [_resample(p, bin_mm) for p in wall_polylines_mm if len(p)]
        centres = np.vstack(parts) if parts else np.zeros((0, 2))
        if not np.all(np.isfinite(centres)):
            raise FieldError("wall_polylines_mm", "must hold finite coordinates")
        self.bin_mm = float(bin_mm)
        self.max_distance_mm = float(max_distance_mm)
        self.centres_mm = centres
        self.max_f_N = np.zeros(len(centres))
        self.counts = np.zeros(len(centres), dtype=np.int64)
        self.rejected = 0

    @classmethod
    def from_points(cls, points_mm: np.ndarray, bin_mm: float = 1.0,
                    max_distance_mm: float = 5.0) -> WallForceMap:
        """A map over a cloud of wall points (n, 2) mm (e.g. the segmented vessel boundary):
        one bin per occupied bin_mm grid cell, centred on the mean of its points."""
        p = np.asarray(points_mm, dtype=float).reshape(-1, 2)
        if not len(p):
            return cls([], bin_mm, max_distance_mm)
        cells = np.floor(p / bin_mm).astype(np.int64)
        _, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.reshape(-1)
        sums = np.zeros((len(counts), 2))
        np.add.at(sums, inverse, p)
        return cls([c[None, :] for c in sums / counts[:, None]], bin_mm, max_distance_mm)

    def __len__(self) -> int:
        return len(self.centres_mm)

    def add(self, x_mm: float | np.ndarray, y_mm: float | np.ndarray,
            f_N: float | np.ndarray) -> int:
        """Credit contact force(s) f_N at (x_mm, y_mm) (scalars or equal-length arrays) to
        their nearest bins; non-finite entries are ignored. Returns how many were credited."""
        x = np.atleast_1d(np.asarray(x_mm, dtype=float)).ravel()
        y = np.atleast_1d(np.asarray(y_mm, dtype=float)).ravel()
        f = np.atleast_1d(np.asarray(f_N, dtype=float)).ravel()
        if not (len(x) == len(y) == len(f)):
            raise FieldError("x_mm", f"x_mm, y_mm and f_N differ in length "
                             f"({len(x)}, {len(y)}, {len(f)})")
        ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(f)
        x, y, f = x[ok], y[ok], f[ok]
        if not len(x):
            return 0
        if not len(self.centres_mm):
            self.rejected += len(x)
            return 0
        d2 = ((self.centres_mm[None, :, 0] - x[:, None]) ** 2
              + (self.centres_mm[None, :, 1] - y[:, None]) ** 2)
        nearest = np.argmin(d2, axis=1)
        near = d2[np.arange(len(x)), nearest] <= self.max_distance_mm ** 2
        self.rejected += int((~near).sum())
        nearest, f = nearest[near], f[near]
        np.maximum.at(self.max_f_N, nearest, f)
        np.add.at(self.counts, nearest, 1)
        return int(near.sum())

    def reset(self) -> None:
        """Forget every contact (a new trial starts)."""
        self.max_f_N[:] = 0.0
        self.counts[:] = 0
        self.rejected = 0

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        """(points_mm (n, 2), f_N (n,)) of the bins that have seen a contact."""
        hit = self.counts > 0
        return self.centres_mm[hit].copy(), self.max_f_N[hit].copy()

    def maximum(self) -> tuple[float, float, float] | None:
        """(x_mm, y_mm, f_N) of the bin with the largest force, None before any contact."""
        if not self.counts.any():
            return None
        hit = np.flatnonzero(self.counts > 0)
        k = hit[int(np.argmax(self.max_f_N[hit]))]
        return float(self.centres_mm[k, 0]), float(self.centres_mm[k, 1]), float(self.max_f_N[k])

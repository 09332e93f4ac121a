"""Piecewise-linear property profiles along the wire (EI, rest curvature), given by distance
from the tip, and the integrals of them that the mesh needs.

A profile may jump: two table rows at the same distance are a step (the value on the tip side,
then the one on the body side), as a 10 mm angled tip is written ([[0, k], [10, k], [10, 0]]).
The element integrals split an element at a step, so an element across one gets the exact
integral on each side, not that of a line drawn across the jump.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)


def tip_table_problem(distances: Sequence[float], where: Callable[[int], str]
                      ) -> tuple[int, str] | None:
    """Why the distances (mm, in row order) of a profile table are refused, as (row index,
    reason), or None. At most two rows may share a distance (a step), not at the tip, and a
    table with a step lists its rows by non-decreasing distance (the order of the step's two
    rows says which side is which; a table without one may come in any order). where(i) names
    row i in the reason ("line 4", "ei_profile[3]")."""
    d = [float(x) for x in distances]
    seen: dict[float, list[int]] = {}
    for i, x in enumerate(d):
        rows = seen.setdefault(x, [])
        if len(rows) == 2:
            return i, (f"a third row at distance {x!r} mm (also {where(rows[0])} and "
                       f"{where(rows[1])}): a step takes exactly two rows, the value on the tip "
                       "side, then the one on the body side")
        if rows and x == 0.0:
            return i, (f"duplicate distance 0 mm (also {where(rows[0])}): a step there would "
                       "have no tip side")
        rows.append(i)
    steps = [x for x, rows in seen.items() if len(rows) == 2]
    for i in range(1, len(d)):
        if steps and d[i] < d[i - 1]:
            return i, (f"distance {d[i]!r} mm after {d[i - 1]!r} mm ({where(i - 1)}): a table "
                       f"with a step (at {steps[0]!r} mm) must list its rows by non-decreasing "
                       "distance from the tip")
    return None


def _interp(x: np.ndarray | float, xp: np.ndarray, fp: np.ndarray, *, right: bool
            ) -> np.ndarray:
    """np.interp (piecewise linear, constant beyond the ends) for non-decreasing knots xp, where
    a repeated knot is a step: exactly there, the value after it (right) or before it."""
    x = np.asarray(x, dtype=float)
    out = np.asarray(np.interp(x, xp, fp))
    steps = np.flatnonzero(np.diff(xp) == 0)
    for k in steps if right else steps[::-1]:  # the outermost row of a repeated knot wins
        out = np.where(x == xp[k], fp[k + 1] if right else fp[k], out)
    return out


@dataclass(frozen=True)
class ArcProfile:
    """A piecewise-linear function of arc length s from the base on [0, L], constant beyond its
    knots.

    Built from a table keyed by distance from the tip, as guidewire data sheets and the paper's
    Algorithm 2 give it. `s_knots_mm` is non-decreasing and spans exactly [0, L]; a knot that
    appears twice is a step (values: base side, then tip side).
    """

    s_knots_mm: np.ndarray
    values: np.ndarray

    @classmethod
    def from_tip_table(cls, table: np.ndarray, length_mm: float) -> ArcProfile:
        """table: (k, 2) rows [distance_from_tip_mm, value] by distance (stable-sorted here);
        two rows at one distance are a step, the tip side first. The ends take the value
        inside the wire (the body side of a step at the tip, the tip side of one at the base)."""
        rows = np.asarray(table, dtype=float).reshape(-1, 2)
        rows = rows[np.argsort(rows[:, 0], kind="stable")]
        distance, value = rows[:, 0], rows[:, 1]
        inside = (distance > 0.0) & (distance < length_mm)
        knots_d = np.concatenate(([0.0], distance[inside], [length_mm]))
        knots_v = np.concatenate(([_interp(0.0, distance, value, right=True)],
                                  value[inside],
                                  [_interp(length_mm, distance, value, right=False)]))
        return cls(s_knots_mm=(length_mm - knots_d)[::-1].copy(), values=knots_v[::-1].copy())

    @classmethod
    def constant(cls, value: float, length_mm: float) -> ArcProfile:
        return cls(np.array([0.0, length_mm]), np.array([value, value]))

    def __call__(self, s_mm: np.ndarray) -> np.ndarray:
        """The profile at s_mm; exactly at a step, its value on the tip side."""
        return _interp(s_mm, self.s_knots_mm, self.values, right=True)

    @property
    def is_zero(self) -> bool:
        return not np.any(self.values)

    @property
    def steps_mm(self) -> np.ndarray:
        """Arc lengths (sorted) where the profile jumps."""
        return self.s_knots_mm[1:][np.diff(self.s_knots_mm) == 0]

    def integral(self, s_mm: np.ndarray) -> np.ndarray:
        """Exact integral from 0 to s of the profile (s inside [0, L]); a step adds nothing."""
        s = np.asarray(s_mm, dtype=float)
        knots, vals = self.s_knots_mm, self.values
        widths = np.diff(knots)
        slopes = np.divide(np.diff(vals), widths, out=np.zeros_like(widths), where=widths > 0)
        cumulative = np.concatenate(([0.0], np.cumsum(0.5 * (vals[:-1] + vals[1:]) * widths)))
        i = np.minimum(np.maximum(np.searchsorted(knots, s, side="right") - 1, 0), len(widths) - 1)
        ds = s - knots[i]
        return cumulative[i] + vals[i] * ds + 0.5 * slopes[i] * ds * ds


def split_at(cuts_mm: np.ndarray, s_start_mm: np.ndarray, s_end_mm: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start (p,), end (p,), owner (p,)): the intervals [s_start, s_end] (e,) cut at every
    sorted cut strictly inside one (an interval without one is a single piece); owner is the
    interval each piece belongs to."""
    a = np.asarray(s_start_mm, dtype=float)
    b = np.asarray(s_end_mm, dtype=float)
    cuts = np.asarray(cuts_mm, dtype=float)
    lo = np.searchsorted(cuts, a, side="right")  # the first cut past the start
    count = np.maximum(np.searchsorted(cuts, b, side="left") - lo, 0) + 1
    owner = np.repeat(np.arange(len(a)), count)
    k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    if not len(cuts):
        return a, b, owner
    cut = lo[owner] + k  # the cut that ends piece k (unless it is the last)
    start = np.where(k == 0, a[owner], cuts[np.clip(cut - 1, 0, len(cuts) - 1)])
    end = np.where(k == count[owner] - 1, b[owner], cuts[np.clip(cut, 0, len(cuts) - 1)])
    return start, end, owner


def _gauss_flexibility(profile: ArcProfile, s_start_mm: np.ndarray, s_end_mm: np.ndarray
                       ) -> np.ndarray:
    """bending_flexibility by a 4-point Gauss rule per interval (exact where 1/EI is smooth)."""
    half = 0.5 * (s_end_mm - s_start_mm)
    mid = 0.5 * (s_end_mm + s_start_mm)
    xi = 0.5 * (1.0 + _GAUSS_X)
    points = mid[:, None] + half[:, None] * _GAUSS_X[None, :]
    weighted = (half[:, None] / profile(points)) * _GAUSS_W[None, :]
    return np.column_stack([weighted @ (1 - xi) ** 2, -(weighted @ (xi * (1 - xi))),
                            weighted @ xi**2])


def bending_flexibility(profile: ArcProfile, s_start_mm: np.ndarray, s_end_mm: np.ndarray
                        ) -> np.ndarray:
    """(e, 3) integrals [f11, f12, f22] of [(1-xi)^2, -xi(1-xi), xi^2] / EI over each element:
    the exact end-rotation flexibility (unit-load method) of a simply supported element whose
    EI varies along it. A single averaged EI per element makes the inverse problem converge
    only as h^2 on a tapered wire; this keeps the element exact for linear local bending.
    An element across a step of EI is the sum of its pieces on either side (a jump is beyond
    a Gauss rule)."""
    a = np.asarray(s_start_mm, dtype=float)
    b = np.asarray(s_end_mm, dtype=float)
    start, end, owner = split_at(profile.steps_mm, a, b)
    flex = _gauss_flexibility(profile, start, end)
    if len(start) == len(a):
        return flex
    # moments of 1/EI over each piece in its own coordinate eta, then in the element's
    # xi = lo + c * eta: integrals of xi^n / EI
    p2 = flex[:, 2]
    p1 = p2 - flex[:, 1]
    p0 = flex[:, 0] + 2.0 * p1 - p2
    h = (b - a)[owner]
    lo, c = (start - a[owner]) / h, (end - start) / h
    m1 = lo * p0 + c * p1
    m2 = lo**2 * p0 + 2.0 * lo * c * p1 + c**2 * p2
    out = np.zeros((len(a), 3))
    np.add.at(out, owner, np.column_stack([p0 - 2.0 * m1 + m2, m2 - m1, m2]))
    return out


def integrate_tangent(angle_at, s_start_mm: np.ndarray, s_end_mm: np.ndarray) -> np.ndarray:
    """Chord vectors (n, 2) of a curve with tangent angle angle_at(s) over each interval."""
    half = 0.5 * (s_end_mm - s_start_mm)
    mid = 0.5 * (s_end_mm + s_start_mm)
    points = mid[:, None] + half[:, None] * _GAUSS_X[None, :]
    angles = angle_at(points)
    dx = half * (np.cos(angles) @ _GAUSS_W)
    dy = half * (np.sin(angles) @ _GAUSS_W)
    return np.stack([dx, dy], axis=1)

"""Flexural rigidity profile EI(distance from tip) from sequential three-point bending tests.

A centrally loaded simply supported span S under force F deflects delta = F S^3 / (48 EI), so
each test row gives EI = F S^3 / (48 delta) [N mm^2] (small-deflection, shear neglected).
Repeated trials at the same position are averaged (mean and sample standard deviation), as in
the seed paper (3 trials per position, 30 mm span). Pure: numpy only, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray


class BendingTests(NamedTuple):
    """Raw test table, one row per test; float arrays of shape (n,). ``ei_from_bending(*tests)``."""

    position_mm: NDArray[np.float64]
    span_mm: NDArray[np.float64]
    force_N: NDArray[np.float64]
    deflection_mm: NDArray[np.float64]


@dataclass(frozen=True)
class BendingProfile:
    """EI per tested position, sorted by distance from the tip; read-only arrays of shape (m,)."""

    distance_from_tip_mm: NDArray[np.float64]
    ei_mean_Nmm2: NDArray[np.float64]
    ei_std_Nmm2: NDArray[np.float64]  # sample std (ddof=1); 0 for a single trial
    n_trials: NDArray[np.int64]

    def ei_profile(self) -> list[list[float]]:
        """Solver table [[distance_from_tip_mm, EI_mean_Nmm2], ...] as plain floats."""
        return [[float(d), float(e)] for d, e in zip(self.distance_from_tip_mm,
                                                     self.ei_mean_Nmm2, strict=True)]


def three_point_ei(span_mm: ArrayLike, force_N: ArrayLike, deflection_mm: ArrayLike) -> NDArray:
    """EI = F S^3 / (48 delta) [N mm^2], elementwise (no validation)."""
    s = np.asarray(span_mm, dtype=float)
    return np.asarray(force_N, dtype=float) * s**3 / (48.0 * np.asarray(deflection_mm, dtype=float))


def _column(name: str, values: ArrayLike) -> NDArray[np.float64]:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: not numeric ({exc})") from None
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{name}: NaN or infinite value at row {bad}")
    return arr


def ei_from_bending(position_mm: ArrayLike, span_mm: ArrayLike, force_N: ArrayLike,
                    deflection_mm: ArrayLike) -> BendingProfile:
    """Group three-point-bending rows by position (exact equality) into an EI profile.

    Inputs are equal-length 1-D arrays, one row per test: position of the loading point from the
    distal tip [mm] (>= 0), support span [mm], peak force [N] and mid-span deflection [mm] (> 0).
    Raises ValueError naming the cause (empty input, mismatched lengths, NaN/inf, non-positive
    span/force/deflection, negative position).
    """
    cols = {
        "position_mm": _column("position_mm", position_mm),
        "span_mm": _column("span_mm", span_mm),
        "force_N": _column("force_N", force_N),
        "deflection_mm": _column("deflection_mm", deflection_mm),
    }
    lengths = {k: v.size for k, v in cols.items()}
    if len(set(lengths.values())) != 1:
        raise ValueError(f"mismatched lengths: {lengths}")
    if lengths["position_mm"] == 0:
        raise ValueError("empty input: no bending tests given")
    for name in ("span_mm", "force_N", "deflection_mm"):
        bad = np.flatnonzero(cols[name] <= 0.0)
        if bad.size:
            raise ValueError(f"non-positive {name} at row {int(bad[0])}: "
                             f"{cols[name][bad[0]]!r} (must be > 0)")
    bad = np.flatnonzero(cols["position_mm"] < 0.0)
    if bad.size:
        raise ValueError(f"negative position_mm at row {int(bad[0])}: "
                         f"{cols['position_mm'][bad[0]]!r} (distance from tip must be >= 0)")

    ei = three_point_ei(cols["span_mm"], cols["force_N"], cols["deflection_mm"])
    dist, inverse, counts = np.unique(cols["position_mm"], return_inverse=True, return_counts=True)
    sums = np.bincount(inverse, weights=ei, minlength=dist.size)
    mean = sums / counts
    sq = np.bincount(inverse, weights=(ei - mean[inverse]) ** 2, minlength=dist.size)
    std = np.zeros_like(mean)
    multi = counts > 1
    std[multi] = np.sqrt(sq[multi] / (counts[multi] - 1))

    arrays = (dist.astype(float), mean, std, counts.astype(np.int64))
    for a in arrays:
        a.setflags(write=False)
    return BendingProfile(*arrays)

"""Estimated contact forces against a ground truth (a simulated trial's truth_contacts.csv):
contacts matched frame by frame by position, the relative error of their normal forces, and
how far apart the two force maps have their maximum."""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import LumenForceError

MATCH_MM = 3.0  # a truth and an estimated contact closer than this in one frame are one
MIN_TRUTH_N = 1e-3  # truth contacts weaker than this are below what an image can show


class CompareError(LumenForceError, ValueError):
    """A contacts file that cannot be compared; the message names the file and the row."""


@dataclass(frozen=True)
class Comparison:
    """truth: truth contacts (>= min_truth_N); matched: of them, with an estimate within
    match_mm; median_rel_error / p90_rel_error: of |fn_est - fn_true| / fn_true over the
    matched; median_signed_error: the bias; truth_max / estimate_max: (frame, x_mm, y_mm, f_N)
    of the strongest contact in each (the force map's maximum); max_distance_mm between them."""

    truth: int
    matched: int
    median_rel_error: float
    p90_rel_error: float
    median_signed_error: float
    truth_max: tuple[int, float, float, float]
    estimate_max: tuple[int, float, float, float]
    max_distance_mm: float

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _optional(text: str | None) -> float:
    return float(text) if text not in (None, "") else math.nan


def read_contacts(path: Path) -> list[dict[str, float]]:
    """The rows of a contacts.csv (frame, x_mm, y_mm, fn_N, f_N as numbers; f_lo_N and f_hi_N
    too, NaN where the file has none: a truth, or a file from before the intervals)."""
    rows = []
    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            for line, row in enumerate(reader, start=2):
                try:
                    rows.append({"frame": int(row["frame"]), **{
                        k: float(row[k]) for k in ("x_mm", "y_mm", "fn_N", "f_N")},
                        "f_lo_N": _optional(row.get("f_lo_N")),
                        "f_hi_N": _optional(row.get("f_hi_N"))})
                except (KeyError, TypeError, ValueError):
                    raise CompareError(f"{path}, line {line}: needs numeric frame, x_mm, y_mm, "
                                       "fn_N and f_N") from None
    except OSError as exc:
        raise CompareError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    return rows


def _by_frame(rows: Iterable[Mapping[str, float]]) -> dict[int, list[Mapping[str, float]]]:
    out: dict[int, list[Mapping[str, float]]] = defaultdict(list)
    for r in rows:
        out[int(r["frame"])].append(r)
    return out


def _strongest(rows: list[Mapping[str, float]]) -> tuple[int, float, float, float]:
    if not rows:
        return (-1, math.nan, math.nan, math.nan)
    r = max(rows, key=lambda r: r["f_N"])
    return (int(r["frame"]), float(r["x_mm"]), float(r["y_mm"]), float(r["f_N"]))


@dataclass(frozen=True)
class Matches:
    """Matched contact pairs (arrays over the pairs): frame, true and estimated normal force
    (N) and the estimate's distance (mm); truth: how many truth contacts there were; the true
    and estimated force magnitudes and the estimate's 90 % interval (NaN: none)."""

    frame: np.ndarray
    truth_fn_N: np.ndarray
    estimate_fn_N: np.ndarray
    distance_mm: np.ndarray
    truth: int
    truth_f_N: np.ndarray
    estimate_f_N: np.ndarray
    estimate_lo_N: np.ndarray
    estimate_hi_N: np.ndarray

    @property
    def rel_error(self) -> np.ndarray:
        return (self.estimate_fn_N - self.truth_fn_N) / self.truth_fn_N

    def coverage(self, lo_N: float = 0.0, hi_N: float = math.inf) -> dict[str, float]:
        """Of the pairs with an interval and a true |F| in [lo_N, hi_N): how many, the
        fraction whose true |F| lies in its interval, and the median width relative to the
        estimate."""
        known = (np.isfinite(self.estimate_lo_N) & np.isfinite(self.estimate_hi_N)
                 & (self.truth_f_N >= lo_N) & (self.truth_f_N < hi_N))
        t, lo, hi = self.truth_f_N[known], self.estimate_lo_N[known], self.estimate_hi_N[known]
        inside = (lo <= t) & (t <= hi)
        width = (hi - lo) / np.maximum(self.estimate_f_N[known], 1e-12)
        return {"n": int(known.sum()),
                "coverage": float(inside.mean()) if len(t) else math.nan,
                "width": float(np.median(width)) if len(t) else math.nan}

    @classmethod
    def joined(cls, parts: Sequence[Matches]) -> Matches:
        """The pairs of several comparisons together."""
        fields: dict[str, Any] = {name: np.concatenate([getattr(m, name) for m in parts])
                                  for name in cls.__dataclass_fields__ if name != "truth"}
        return cls(truth=sum(m.truth for m in parts), **fields)


def match_contacts(truth_rows: Sequence[Mapping[str, float]],
                   estimate_rows: Sequence[Mapping[str, float]], match_mm: float = MATCH_MM,
                   min_truth_N: float = MIN_TRUTH_N) -> Matches:
    """Match each frame's truth contacts (fn >= min_truth_N) to its estimates: one to one,
    the assignment of least total distance, a pair kept within match_mm."""
    truth = [r for r in truth_rows if r["fn_N"] >= min_truth_N]
    estimates = _by_frame(estimate_rows)
    pairs: list[tuple[float, ...]] = []
    for frame, rows in _by_frame(truth).items():
        found = estimates.get(frame, [])
        if not found:
            continue
        t = np.array([[r["x_mm"], r["y_mm"]] for r in rows])
        e = np.array([[r["x_mm"], r["y_mm"]] for r in found])
        distance = np.hypot(*(t[:, None, :] - e[None, :, :]).transpose(2, 0, 1))
        ti, ei = linear_sum_assignment(distance)
        for i, j in zip(ti, ei, strict=True):
            if distance[i, j] <= match_mm:
                est = found[j]
                pairs.append((frame, rows[i]["fn_N"], est["fn_N"], distance[i, j],
                              rows[i]["f_N"], est["f_N"], est.get("f_lo_N", math.nan),
                              est.get("f_hi_N", math.nan)))
    cols = np.array(pairs, dtype=float).reshape(-1, 8).T
    return Matches(cols[0].astype(int), cols[1], cols[2], cols[3], len(truth), *cols[4:])


def compare_contacts(truth_rows: Sequence[Mapping[str, float]],
                     estimate_rows: Sequence[Mapping[str, float]], match_mm: float = MATCH_MM,
                     min_truth_N: float = MIN_TRUTH_N) -> Comparison:
    """Match each frame's truth contacts to its estimates (one to one, nearest first, within
    match_mm) and compare their normal forces."""
    matches = match_contacts(truth_rows, estimate_rows, match_mm, min_truth_N)
    err = matches.rel_error
    truth = [r for r in truth_rows if r["fn_N"] >= min_truth_N]
    truth_max, estimate_max = _strongest(truth), _strongest(list(estimate_rows))
    return Comparison(
        truth=matches.truth, matched=len(err),
        median_rel_error=float(np.median(np.abs(err))) if len(err) else math.nan,
        p90_rel_error=float(np.percentile(np.abs(err), 90)) if len(err) else math.nan,
        median_signed_error=float(np.median(err)) if len(err) else math.nan,
        truth_max=truth_max, estimate_max=estimate_max,
        max_distance_mm=float(math.hypot(truth_max[1] - estimate_max[1],
                                         truth_max[2] - estimate_max[2])))

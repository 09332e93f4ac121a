"""Trial summary metrics beyond `analysis.outputs.summarize` (pure numpy, no database).

The contact-force and shape metrics of a recorded trial come from `summarize`, the function
`lumenforce analyze` writes summary.json with; this module adds the F/T resultant metrics
(Table II) and the consistency check between the estimated contact forces and the sensor.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lumenforce.analysis.outputs import summarize
from lumenforce.values import finite_or_none

SUMMARY_METRICS = ("frames", "duration_s", "max_cf_N", "mean_cf_N", "cf_time_integral_Ns",
                   "resultant_max_N", "resultant_mean_N", "resultant_integral_Ns",
                   "max_length_mm", "mean_length_mm", "mean_deflection_mm", "shape_rmse_mm",
                   "shape_maxe_mm", "consistency_mean_N", "consistency_max_N")
"""The numeric metrics of a trial summary that a report by target averages (Table I: CF and
shape; Table II: the F/T resultant; the estimate-sensor consistency)."""


def _floats(values: Sequence[float | None] | np.ndarray) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float).reshape(-1)


def frame_metrics(t_s: Sequence[float], max_f_N: Sequence[float | None],
                  length_mm: Sequence[float | None], deflection_mm: Sequence[float | None],
                  shape_rmse_mm: Sequence[float | None],
                  shape_maxe_mm: Sequence[float | None], status: Sequence[str] | None = None
                  ) -> dict[str, Any]:
    """`summarize` of the frames, with the frame rate estimated from their times.

    fps = 1 / median frame interval (None with fewer than two distinct times); duration_s =
    frames / fps as in analyze's summary.json (0 when fps is unknown).
    """
    t = _floats(t_s)
    dt = np.diff(np.sort(t))
    dt = dt[dt > 0]
    fps = 1.0 / float(np.median(dt)) if dt.size else None
    out = summarize(t.tolist(), max_f_N, length_mm, deflection_mm, shape_rmse_mm, shape_maxe_mm,
                    fps if fps is not None else 1.0, status)
    if fps is None:
        out["fps"], out["duration_s"] = None, 0.0
    return out


def resultant_metrics(t_s: Sequence[float], fx_N: Sequence[float | None],
                      fy_N: Sequence[float | None], fz_N: Sequence[float | None]
                      ) -> dict[str, float | int | None]:
    """Max, mean and time integral of |F| = sqrt(fx^2 + fy^2 + fz^2) of the F/T samples.

    Samples with a missing component are left out. The integral [N*s] is the trapezoid rule
    over time; the mean is that integral over the time span (as mean_cf_N), the single value
    when there is one sample; None without samples.
    """
    t = _floats(t_s)
    f = np.sqrt(_floats(fx_N) ** 2 + _floats(fy_N) ** 2 + _floats(fz_N) ** 2)
    ok = np.isfinite(f) & np.isfinite(t)
    t, f = t[ok], f[ok]
    order = np.argsort(t, kind="stable")
    t, f = t[order], f[order]
    out: dict[str, float | int | None] = {"resultant_samples": int(f.size),
                                          "resultant_max_N": None, "resultant_mean_N": None,
                                          "resultant_integral_Ns": None}
    if f.size:
        integral = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))
        span = float(t[-1] - t[0])
        out["resultant_max_N"] = finite_or_none(float(np.max(f)))
        out["resultant_integral_Ns"] = finite_or_none(integral)
        out["resultant_mean_N"] = finite_or_none(integral / span if span > 0 else float(f[0]))
    return out


def consistency_metrics(frame_t_s: Sequence[float], sum_fx_N: Sequence[float | None],
                        sum_fy_N: Sequence[float | None], resultant_t_s: Sequence[float],
                        fx_N: Sequence[float | None], fy_N: Sequence[float | None]
                        ) -> dict[str, float | int | None]:
    """Estimated contact-force sum on the phantom against the measured F/T resultant.

    For each frame with a force sum (sum_fx_N, sum_fy_N) and a time inside the span of the F/T
    samples, the resultant's (fx, fy) is interpolated linearly to the frame time and the
    difference |(sum_fx - fx, sum_fy - fy)| [N] taken; returns its mean and max over those
    frames and their number (None/0 when no frame qualifies).
    """
    tf, sx, sy = _floats(frame_t_s), _floats(sum_fx_N), _floats(sum_fy_N)
    tr, rx, ry = _floats(resultant_t_s), _floats(fx_N), _floats(fy_N)
    good = np.isfinite(tr) & np.isfinite(rx) & np.isfinite(ry)
    tr, rx, ry = tr[good], rx[good], ry[good]
    order = np.argsort(tr, kind="stable")
    tr, rx, ry = tr[order], rx[order], ry[order]
    out: dict[str, float | int | None] = {"consistency_frames": 0,
                                          "consistency_mean_N": None, "consistency_max_N": None}
    if not tr.size:
        return out
    use = np.isfinite(tf) & np.isfinite(sx) & np.isfinite(sy) & (tf >= tr[0]) & (tf <= tr[-1])
    if not np.any(use):
        return out
    t = tf[use]
    diff = np.hypot(sx[use] - np.interp(t, tr, rx), sy[use] - np.interp(t, tr, ry))
    out["consistency_frames"] = int(diff.size)
    out["consistency_mean_N"] = finite_or_none(float(np.mean(diff)))
    out["consistency_max_N"] = finite_or_none(float(np.max(diff)))
    return out


def target_report(summaries: Sequence[Mapping[str, Any]], keys: Sequence[str]
                  ) -> dict[str, dict[str, float | int | None]]:
    """Across trials: per metric key, n (trials with a value), mean and std (sample standard
    deviation, ddof = 1; None with fewer than two values), as Table I's mean +- STD."""
    out: dict[str, dict[str, float | int | None]] = {}
    for key in keys:
        vals = np.array([float(s[key]) for s in summaries
                         if isinstance(s.get(key), int | float) and not isinstance(s.get(key),
                                                                                  bool)
                         and math.isfinite(float(s[key]))])
        out[key] = {"n": int(vals.size),
                    "mean": finite_or_none(float(np.mean(vals))) if vals.size else None,
                    "std": finite_or_none(float(np.std(vals, ddof=1))) if vals.size > 1 else None}
    return out

"""Run outputs of `lumenforce analyze`: row-by-row CSV logs and the summary JSON.

CSV cells: integers as is, floats rounded to 10 significant digits in their shortest form
("0.1", "1e-05", "12.5"), strings as is, None/NaN as an empty cell. Every row is flushed
(optionally fsync'ed) so rows already written survive a later failure.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lumenforce.io.trial_files import SUSPECT, OutputError
from lumenforce.values import finite_or_none

SUMMARY_KEYS = ("frames", "fps", "duration_s", "max_cf_N", "mean_cf_N", "cf_time_integral_Ns",
                "max_length_mm", "mean_length_mm", "mean_deflection_mm", "shape_rmse_mm",
                "shape_maxe_mm")


def _values(a: Sequence[float | None] | np.ndarray, n: int, name: str) -> np.ndarray:
    arr = np.array([np.nan if v is None else v for v in a], dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"summary: {name} has {arr.size} values, expected {n} (one per frame)")
    return arr


def summarize(t_s: Sequence[float], max_f_N: Sequence[float | None], length_mm: Sequence,
              deflection_mm: Sequence, shape_rmse_mm: Sequence, shape_maxe_mm: Sequence,
              fps: float, status: Sequence[str] | None = None) -> dict:
    """Summary of a run from per-frame values (None/NaN where a frame has no value).

    ``max_f_N`` is each frame's maximal CF [N]: 0 for an ok frame without contacts, NaN for a
    failed frame. Only frames with a value count. frames = number of frames; duration_s =
    frames / fps; max_cf_N = peak of max_f_N; cf_time_integral_Ns = trapezoid rule over the
    frames with a value (a failed frame is bridged linearly); mean_cf_N = that integral over
    the time span of those frames (the single value if only one); max/mean_length_mm and
    mean_deflection_mm over frames with a value; shape_rmse_mm = sqrt(mean(rmse^2)) (pooled
    RMS, equal weight per frame); shape_maxe_mm = max over frames. Missing -> None.
    With `status` (per frame), a frame flagged "suspect" (its model missed the measured wire)
    counts in none of the force, deflection and shape figures; suspect_frames counts them.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    n = t.size
    cf = _values(max_f_N, n, "max_f_N")
    length = _values(length_mm, n, "length_mm")
    defl = _values(deflection_mm, n, "deflection_mm")
    rmse = _values(shape_rmse_mm, n, "shape_rmse_mm")
    maxe = _values(shape_maxe_mm, n, "shape_maxe_mm")
    suspect = (np.zeros(n, bool) if status is None
               else np.array([s == SUSPECT for s in status], dtype=bool))
    if suspect.shape != (n,):
        raise ValueError(f"summary: status has {suspect.size} values, expected {n}")
    for a in (cf, defl, rmse, maxe):
        a[suspect] = np.nan

    def pick(a: np.ndarray, fn: Any) -> float | None:
        a = a[np.isfinite(a)]
        return finite_or_none(float(fn(a))) if a.size else None

    ok = np.isfinite(cf)
    t_ok, cf_ok = t[ok], cf[ok]
    integral: float | None = None
    mean_cf: float | None = None
    if cf_ok.size:
        integral = float(np.sum(0.5 * (cf_ok[1:] + cf_ok[:-1]) * np.diff(t_ok)))
        span = float(t_ok[-1] - t_ok[0])
        mean_cf = integral / span if span > 0 else float(cf_ok[0])
    return {
        "frames": int(n),
        "fps": float(fps),
        "duration_s": n / float(fps),
        "max_cf_N": pick(cf, np.max),
        "mean_cf_N": finite_or_none(mean_cf),
        "cf_time_integral_Ns": finite_or_none(integral),
        "max_length_mm": pick(length, np.max),
        "mean_length_mm": pick(length, np.mean),
        "mean_deflection_mm": pick(defl, np.mean),
        "shape_rmse_mm": pick(rmse, lambda a: math.sqrt(float(np.mean(a**2)))),
        "shape_maxe_mm": pick(maxe, np.max),
        "suspect_frames": int(suspect.sum()),
    }


def write_summary(path: str | Path, t_s: Sequence[float], max_f_N: Sequence[float | None],
                  length_mm: Sequence, deflection_mm: Sequence, shape_rmse_mm: Sequence,
                  shape_maxe_mm: Sequence, fps: float, extra: Mapping[str, Any] | None = None,
                  status: Sequence[str] | None = None) -> dict:
    """Compute :func:`summarize`, add ``extra`` keys, write it as JSON (null for missing)."""
    summary = summarize(t_s, max_f_N, length_mm, deflection_mm, shape_rmse_mm, shape_maxe_mm,
                        fps, status)
    summary.update(extra or {})
    path = Path(path)
    try:
        path.write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return summary

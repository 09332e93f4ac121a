"""Builders of the `/ws/live` JSON messages and of the recorder's rows (pure functions).

Every number goes out finite or as null (JSON has no NaN); units are in the names (mm, s, N,
N*mm, MPa, deg); positions are in the image mm frame (x right, y down). Floats are rounded to
what a display needs (0.1 um, 0.1 mN) to keep the messages small.
"""

from __future__ import annotations

import base64
import math
import time
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from lumenforce.io.trial_files import RESULTANT_COLUMNS, ROBOT_COLUMNS, WITH_FORCES

from ..devices.protocols import FTSample, RobotTelemetry
from ..values import finite_or_none, plain

ALARM_KINDS = ("cf_limit", "device", "connection", "monitor", "storage", "ft_tare")
ALARM_LEVELS = ("red", "amber")  # of an active cf_limit alarm: over the limit, may exceed it


def num(value: Any, digits: int = 6) -> float | None:
    """A JSON-safe number: None for None/NaN/inf, else a float rounded to `digits` decimals."""
    x = finite_or_none(value)
    return None if x is None else round(x, digits)


cell = plain  # a recorder cell: NaN/inf floats become None, numpy scalars plain Python


def decimate_polyline(points: np.ndarray, step_mm: float) -> np.ndarray:
    """The polyline (n, 2) thinned to points at least step_mm apart along it (first and last
    points kept)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) <= 2 or step_mm <= 0:
        return p
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    bucket = np.floor(arc / step_mm).astype(np.int64)
    keep = np.flatnonzero(np.diff(bucket, prepend=-1) > 0)  # first point of every bucket
    if keep[-1] != len(p) - 1:
        if arc[-1] - arc[keep[-1]] < 0.5 * step_mm and len(keep) > 1:
            keep = keep[:-1]
        keep = np.append(keep, len(p) - 1)
    return p[keep]


def contact_sum(contacts: Sequence[dict[str, Any]]) -> tuple[float, float]:
    """(fx, fy) N: the vector sum of the estimated contact forces as forces ON THE PHANTOM
    (the contacts carry the wall's force on the wire: the phantom gets the opposite), the
    quantity the F/T sensor under the phantom measures."""
    fx = -sum(float(c["fx_N"]) for c in contacts)
    fy = -sum(float(c["fy_N"]) for c in contacts)
    return fx, fy


def frame_message(result: Any, *, captured_unix_s: float, latency_ms: float,
                  centerline_mm: np.ndarray | None, stress: np.ndarray | None,
                  over_limit: bool, recording_trial: int | None,
                  source_frame: int | None = None) -> dict[str, Any]:
    """The "frame" message of one FrameResult (see the module docstring for units);
    source_frame: the frame's number at its source (a video file's frame number, as in
    analyze's `frame` column; the running index for a live camera). Each contact carries
    f_lo_N, f_hi_N (the 90 % interval of its f_N, null: unknown); max_f_lo_N, max_f_hi_N
    are the interval of the contact with the largest f_N (null without contacts)."""
    ok = result.status in WITH_FORCES
    contacts: list[dict[str, Any]] = [
        {"id": int(c["contact_id"]), "x_mm": num(c["x_mm"], 4),
         "y_mm": num(c["y_mm"], 4), "fx_N": num(c["fx_N"]), "fy_N": num(c["fy_N"]),
         "f_N": num(c["f_N"]), "fn_N": num(c["fn_N"]), "ft_N": num(c["ft_N"]),
         "f_lo_N": num(c["f_lo_N"]), "f_hi_N": num(c["f_hi_N"]),
         "s_mm": num(c["s_mm"], 3)} for c in result.contacts]
    top = max((c for c in contacts if c["f_N"] is not None),
              key=lambda c: c["f_N"], default=None)  # the interval of the largest CF
    sum_fx, sum_fy = contact_sum(result.contacts) if ok else (math.nan, math.nan)
    tip = [num(result.tip_mm[0], 4), num(result.tip_mm[1], 4)]
    return {
        "type": "frame", "frame": int(result.index),
        "source_frame": int(result.index if source_frame is None else source_frame),
        "t_s": num(result.t_s),
        "captured_unix_s": num(captured_unix_s), "status": result.status,
        "message": result.message, "latency_ms": num(latency_ms, 3),
        "centerline_mm": ([] if centerline_mm is None
                          else np.round(np.asarray(centerline_mm, float), 3).tolist()),
        "tip_mm": tip if None not in tip else None,
        "contacts": contacts,
        "max_f_N": num(result.max_f_N),
        "max_f_lo_N": None if top is None else top["f_lo_N"],
        "max_f_hi_N": None if top is None else top["f_hi_N"],
        "max_stress_MPa": num(result.max_stress_MPa, 3),
        "stress_MPa": ([] if stress is None else np.round(stress, 3).tolist()),
        "shape_rmse_mm": num(result.shape_rmse_mm, 4),
        "length_mm": num(result.length_mm, 3),
        "sum_fx_N": num(sum_fx), "sum_fy_N": num(sum_fy),
        "over_limit": bool(over_limit), "recording_trial": recording_trial,
    }


def frame_row(result: Any, latency_ms: float) -> dict[str, Any]:
    """The recorder's frame row: frames.csv columns + deflection_mm, sum_fx_N, sum_fy_N,
    latency_ms (NaN -> None)."""
    ok = result.status in WITH_FORCES
    sum_fx, sum_fy = contact_sum(result.contacts) if ok else (None, None)
    row = {**result.frame_row(), "deflection_mm": result.deflection_mm,
           "sum_fx_N": sum_fx, "sum_fy_N": sum_fy, "latency_ms": latency_ms}
    return {k: cell(v) for k, v in row.items()}


def contact_rows(result: Any) -> list[dict[str, Any]]:
    """The recorder's contact rows (CONTACT_COLUMNS) of one FrameResult."""
    return [{k: cell(v) for k, v in row.items()} for row in result.contact_rows()]


def ft_message(sample: FTSample, bias: tuple[float, ...] = (0.0,) * 6,
               tared_unix_s: float | None = None) -> dict[str, Any]:
    """The "ft" message: one tared F/T sample (N, N*mm) and its force magnitude f_N; the raw
    one's raw_f_N, the bias's bias_f_N and when it was taken (tared_unix_s, None: never)."""
    raw = (sample.fx_N + bias[0], sample.fy_N + bias[1], sample.fz_N + bias[2])
    return {"type": "ft", "t_s": num(sample.t_s), "fx_N": num(sample.fx_N),
            "fy_N": num(sample.fy_N), "fz_N": num(sample.fz_N), "tx_Nmm": num(sample.tx_Nmm, 4),
            "ty_Nmm": num(sample.ty_Nmm, 4), "tz_Nmm": num(sample.tz_Nmm, 4),
            "f_N": num(math.hypot(sample.fx_N, sample.fy_N, sample.fz_N)),
            "raw_f_N": num(math.hypot(*raw)), "bias_f_N": num(math.hypot(*bias[:3])),
            "tared_unix_s": None if tared_unix_s is None else num(tared_unix_s, 3)}


def resultant_row(sample: FTSample, bias: tuple[float, ...] = (0.0,) * 6) -> dict[str, Any]:
    """The recorder's resultant row (RESULTANT_COLUMNS): the tared sample, the bias used."""
    return dict(zip(RESULTANT_COLUMNS, (cell(sample.t_s), *map(cell, sample.as_tuple()),
                                        *map(cell, bias)), strict=True))


def robot_message(telemetry: RobotTelemetry, flags: dict[str, Any] | None = None
                  ) -> dict[str, Any]:
    """The "robot" message: measured telemetry plus the jog controller's flags (jog_active,
    estop, insert_blocked; False when there is no controller)."""
    extra = {"jog_active": False, "estop": False, "insert_blocked": False, **(flags or {})}
    return {"type": "robot", "t_s": num(telemetry.t_s),
            "insertion_mm": num(telemetry.insertion_mm, 4),
            "rotation_deg": num(telemetry.rotation_deg, 3),
            "insertion_mm_s": num(telemetry.insertion_mm_s, 4),
            "rotation_deg_s": num(telemetry.rotation_deg_s, 3), "state": telemetry.state,
            "message": telemetry.message, **extra}


def robot_row(telemetry: RobotTelemetry) -> dict[str, Any]:
    """The recorder's robot row (ROBOT_COLUMNS + state)."""
    row = {k: cell(getattr(telemetry, k)) for k in ROBOT_COLUMNS}
    row["state"] = telemetry.state
    return row


def alarm_message(kind: str, active: bool, message: str, since_unix_s: float | None,
                  device: str | None = None, level: str | None = None) -> dict[str, Any]:
    """An "alarm" message; kind cf_limit, device (which one), connection, monitor (no analysed
    frame for too long), storage (the recorder cannot keep up or drops rows) or ft_tare (a
    tare was skipped or failed: the F/T values carry the old bias). level (an active
    cf_limit alarm's, else absent): "red", a contact's estimated CF is over the limit, or
    "amber", only the upper bound of a contact's 90 % interval is (the CF may exceed it)."""
    if kind not in ALARM_KINDS:
        raise ValueError(f"alarm kind must be one of {ALARM_KINDS}, got {kind!r}")
    if level is not None and level not in ALARM_LEVELS:
        raise ValueError(f"alarm level must be one of {ALARM_LEVELS}, got {level!r}")
    out = {"type": "alarm", "kind": kind, "active": bool(active), "message": message,
           "since_unix_s": num(since_unix_s)}
    if device is not None:
        out["device"] = device
    if level is not None:
        out["level"] = level
    return out


def may_exceed_text(f_N: float, f_hi_N: float, cf_limit_N: float,
                    contact_id: int | None = None) -> str:
    """The amber cf_limit alarm's message: the contact's estimate, the upper bound of its
    90 % interval and the limit (N), e.g. "CF may exceed the 0.30 N limit: 0.26 N, up to
    0.34 N (90 %) at contact #1"."""
    digits = max(2, 1 - math.floor(math.log10(cf_limit_N))) if cf_limit_N > 0 else 3
    where = f" at contact #{int(contact_id)}" if contact_id is not None else ""
    return (f"CF may exceed the {cf_limit_N:.{digits}f} N limit: {f_N:.{digits}f} N, "
            f"up to {f_hi_N:.{digits}f} N (90 %){where}")


def encode_jpeg(image: np.ndarray, width_px: int, quality: int) -> tuple[bytes, int, int]:
    """A (H, W) uint8 frame downscaled to width_px (never up) and JPEG-encoded: (bytes,
    width, height). INTER_AREA resampling: cheap and alias-free (~2 ms for 1080p -> 640)."""
    h, w = image.shape[:2]
    if width_px < w:
        height = max(1, round(h * width_px / w))
        image = cv2.resize(image, (width_px, height), interpolation=cv2.INTER_AREA)
    ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buffer.tobytes(), int(image.shape[1]), int(image.shape[0])


def image_message(frame_index: int, image: np.ndarray, *, width_px: int, quality: int,
                  mm_per_px: tuple[float, float], origin_mm: tuple[float, float] = (0.0, 0.0)
                  ) -> dict[str, Any]:
    """The "image" message: the downscaled frame as base64 JPEG; mm_per_px_x/y are the mm of
    one pixel OF THE SENT IMAGE (the frame's scale times the downscale factor)."""
    data, width, height = encode_jpeg(image, width_px, quality)
    factor_x = image.shape[1] / width
    factor_y = image.shape[0] / height
    return {"type": "image", "frame": int(frame_index),
            "jpeg_b64": base64.b64encode(data).decode("ascii"), "width": width,
            "height": height, "mm_per_px_x": num(mm_per_px[0] * factor_x, 8),
            "mm_per_px_y": num(mm_per_px[1] * factor_y, 8),
            "origin_mm": [num(origin_mm[0], 4), num(origin_mm[1], 4)]}


def cf_map_message(points_mm: np.ndarray, f_N: np.ndarray,
                   maximum: tuple[float, float, float] | None) -> dict[str, Any]:
    """The "cf_map" message: wall bins hit so far and their maximal CF."""
    return {"type": "cf_map", "points_mm": np.round(np.asarray(points_mm, float), 3).tolist(),
            "f_N": [num(f) for f in np.asarray(f_N, float)],
            "max": (None if maximum is None else
                    {"x_mm": num(maximum[0], 3), "y_mm": num(maximum[1], 3),
                     "f_N": num(maximum[2])})}


def _polylines(lines: Sequence[np.ndarray]) -> list[list[list[float]]]:
    return [np.round(np.asarray(p, float), 3).tolist() for p in lines]


def hello_message(role: str, wall_mm: Sequence[np.ndarray], cf_limit_N: float
                  ) -> dict[str, Any]:
    """The first message on a connection: the client's role, the service's clock (unix s:
    with the messages' captured_unix_s the client tells their age), the vessel wall
    polylines and the CF limit."""
    return {"type": "hello", "role": role, "server_unix_s": num(time.time()),
            "wall_mm": _polylines(wall_mm),
            "cf_limit_N": num(cf_limit_N)}


def walls_message(wall_mm: Sequence[np.ndarray]) -> dict[str, Any]:
    """New vessel walls (a recaptured roadmap): the polylines as in the hello."""
    return {"type": "walls", "server_unix_s": num(time.time()), "wall_mm": _polylines(wall_mm)}

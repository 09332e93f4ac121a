"""JSON adapter for image calibrations, and the ``lumenforce calibrate`` runner.

File format (one JSON object; ``null`` where unknown; floats round-trip exactly)::

    {"camera_matrix": [[fx, s, cx], [0, fy, cy], [0, 0, 1]] | null,   # px
     "dist_coeffs": [k1, k2, p1, p2, k3, ...] | null,                # OpenCV order
     "homography_px_to_mm": [[...], [...], [...]],                   # undistorted px -> mm
     "image_size": [width_px, height_px] | null,
     "rms_px": float | null, "board": [nx, ny] | null, "square_mm": float | null,
     "notes": [str, ...]}

Only ``homography_px_to_mm`` is required to load; ``camera_matrix`` and ``dist_coeffs`` come
together. Errors are :class:`CalibrationFileError` naming the file and the key.
"""

from __future__ import annotations

import json
import math
import re
from os import PathLike
from pathlib import Path

import cv2
import numpy as np

from lumenforce.core.calibration import (
    BoardNotFoundError,
    Calibration,
    CalibrationError,
    CalibrationResult,
    calibrate_checkerboard,
)

StrPath = str | PathLike[str]
KEYS = ("camera_matrix", "dist_coeffs", "homography_px_to_mm", "image_size", "rms_px", "board",
        "square_mm", "notes")


class CalibrationFileError(CalibrationError):
    """Unreadable or malformed calibration/image file; ``path`` and ``key`` (or None)."""

    def __init__(self, path: StrPath, key: str | None, message: str) -> None:
        self.path, self.key, self.reason = str(path), key, message
        where = f" key {key!r}:" if key else ""
        super().__init__(f"{self.path}:{where} {message}")


def calibration_to_dict(obj: CalibrationResult | Calibration) -> dict:
    """The JSON object of a calibration (result metadata stays null for a bare Calibration)."""
    res = obj if isinstance(obj, CalibrationResult) else None
    cal = obj.calibration if isinstance(obj, CalibrationResult) else obj
    return {
        "camera_matrix": None if cal.camera_matrix is None else cal.camera_matrix.tolist(),
        "dist_coeffs": None if cal.dist_coeffs is None else cal.dist_coeffs.tolist(),
        "homography_px_to_mm": cal.homography.tolist(),
        "image_size": None if cal.image_size is None else list(cal.image_size),
        "rms_px": None if res is None else res.rms_px,
        "board": None if res is None else list(res.board),
        "square_mm": None if res is None else res.square_mm,
        "notes": [] if res is None else list(res.notes),
    }


def save_calibration(path: StrPath, result_or_calibration: CalibrationResult | Calibration
                     ) -> None:
    """Write a calibration (or a calibration result with its metadata) as JSON."""
    text = json.dumps(calibration_to_dict(result_or_calibration), indent=2, allow_nan=False)
    try:
        Path(path).write_text(text + "\n", encoding="utf-8")
    except OSError as exc:
        raise CalibrationFileError(path, None, f"cannot write ({exc.strerror})") from None


def _numbers(path: StrPath, key: str, value, shape: tuple[int | None, ...]) -> np.ndarray:
    """Nested JSON lists of finite numbers with the given shape (None: any length)."""
    want = str(shape).replace("None", "n").replace(",)", ")")

    def ok(v, dims) -> bool:
        if not dims:
            return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        return (isinstance(v, list) and dims[0] in (None, len(v))
                and all(ok(x, dims[1:]) for x in v))

    if not ok(value, shape):
        raise CalibrationFileError(path, key, f"expected a {want} array of finite numbers, "
                                   f"got {json.dumps(value)[:60]}")
    return np.array(value, dtype=float)


def load_calibration(path: StrPath) -> Calibration:
    """Read a calibration JSON file (format in the module docstring)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CalibrationFileError(path, None, "no such calibration file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationFileError(path, None, f"cannot read ({exc})") from None
    return parse_calibration(text, path)


def parse_calibration(text: str, path: StrPath) -> Calibration:
    """A calibration from its JSON text; errors name `path` (the file or upload) and the key."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationFileError(path, None, f"not valid JSON ({exc.msg} at line "
                                   f"{exc.lineno}, column {exc.colno})") from None
    if not isinstance(data, dict):
        raise CalibrationFileError(path, None, "expected a JSON object with key "
                                   "'homography_px_to_mm'")
    hkey = "homography_px_to_mm"
    if data.get(hkey) is None:
        raise CalibrationFileError(path, hkey, "missing required key")
    h = _numbers(path, hkey, data[hkey], (3, 3))
    k = data.get("camera_matrix")
    d = data.get("dist_coeffs")
    if (k is None) != (d is None):
        key = "dist_coeffs" if d is None else "camera_matrix"
        raise CalibrationFileError(path, key, "missing: camera_matrix and dist_coeffs go "
                                   "together (both null for no lens distortion)")
    if k is not None:
        k = _numbers(path, "camera_matrix", k, (3, 3))
        d = _numbers(path, "dist_coeffs", d, (None,))
    size = data.get("image_size")
    if size is not None:
        size = _numbers(path, "image_size", size, (2,))
        if np.any(size <= 0) or np.any(size != np.round(size)):
            raise CalibrationFileError(path, "image_size", f"expected positive integers "
                                       f"[width, height], got {data['image_size']}")
        size = (int(size[0]), int(size[1]))
    try:
        Calibration(h)
    except CalibrationError as exc:
        raise CalibrationFileError(path, hkey, str(exc).split(": ", 1)[-1]) from None
    try:
        return Calibration(h, k, d, size)
    except CalibrationError as exc:
        key = "dist_coeffs" if str(exc).startswith("dist_coeffs") else "camera_matrix"
        raise CalibrationFileError(path, key, str(exc).split(": ", 1)[-1]) from None


def parse_board(text: str) -> tuple[int, int]:
    """'9x6' -> (9, 6): inner corners per row and per column."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", str(text))
    if not m or int(m[1]) < 2 or int(m[2]) < 2:
        raise CalibrationError(f"board {text!r}: expected inner corners as COLSxROWS with "
                               "each >= 2, e.g. '9x6'")
    return int(m[1]), int(m[2])


def decode_gray(data: bytes, name: StrPath) -> np.ndarray:
    """An image file's bytes as 8-bit gray (CalibrationFileError naming `name` if not)."""
    img = (cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
           if data else None)
    if img is None:
        raise CalibrationFileError(name, None, "cannot read image (unsupported or corrupt)")
    return img


def calibrate_images(images: list[np.ndarray], names: list[str], board: str,
                     square_mm: float) -> CalibrationResult:
    """Calibrate from decoded checkerboard images (the first = the phantom plane); errors name
    the image by `names`. The one calibration both `lumenforce calibrate` and the service's
    checkerboard upload use."""
    nx_ny = parse_board(board)
    if not images:
        raise CalibrationError("no images given: need >= 1 checkerboard image (>= 3 for "
                               "lens distortion)")
    for img, name in zip(images, names, strict=True):
        if img.shape != images[0].shape:
            raise CalibrationFileError(name, None, f"image size {img.shape[1]}x{img.shape[0]} "
                                       f"differs from {names[0]} "
                                       f"({images[0].shape[1]}x{images[0].shape[0]})")
    try:
        return calibrate_checkerboard(images, nx_ny, square_mm)
    except BoardNotFoundError as exc:
        missing = ", ".join(names[i] for i in exc.indices)
        raise BoardNotFoundError(exc.indices, f"checkerboard with {nx_ny[0]}x{nx_ny[1]} inner "
                                 f"corners not found in {missing}") from None


def run_calibrate(image_paths: list[Path], board: str, square_mm: float,
                  out: StrPath) -> CalibrationResult:
    """Read checkerboard images, calibrate (first image = phantom plane), write ``out``."""
    parse_board(board)
    images: list[np.ndarray] = []
    for p in image_paths:
        if not Path(p).is_file():
            raise CalibrationFileError(p, None, "no such image file")
        images.append(decode_gray(Path(p).read_bytes(), p))
    result = calibrate_images(images, [str(p) for p in image_paths], board, square_mm)
    save_calibration(out, result)
    return result

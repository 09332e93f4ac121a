"""Files the setup panel uploads (EI CSVs, calibration JSONs, checkerboard calibrations,
roadmap images), kept in the data folder so that "Write to RIG.toml" can point at them.

Each upload is written beside its final name, checked by the same reader that reads such a
file from RIG.toml, and only then renamed into place: a bad or half-written upload never
takes a name, and a failed check leaves nothing behind."""

from __future__ import annotations

import re
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import TypeVar

import numpy as np

from lumenforce.service.storage.errors import UploadStorageError

T = TypeVar("T")


def upload_path(folder: Path, name: str | None, default_stem: str, suffix: str) -> Path:
    """folder/<safe stem of name>-<UTC stamp><suffix>: never an existing file's name."""
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "-", Path(name or "").stem or default_stem)
    stem = stem.strip("-.") or default_stem
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%fZ")
    return folder / f"{stem[:80]}-{stamp}{suffix}"


def keep_upload(path: Path, write: Callable[[Path], None], check: Callable[[Path], T],
                what: str) -> T:
    """Write an upload to `path` through `write(tmp)`, `check(tmp)` it (its errors pass
    through), then rename it to `path`; the check's result. UploadStorageError names `what`
    when the disk refuses."""
    tmp = path.with_name(path.name + ".upload")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UploadStorageError.of(exc, f"{what} ({path.parent})") from None
    try:
        result = check(tmp)
        tmp.replace(path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UploadStorageError.of(exc, f"{what} ({path})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return result


def bytes_writer(data: bytes) -> Callable[[Path], None]:
    """A `write` for keep_upload that stores the bytes as they came."""

    def write(tmp: Path) -> None:
        tmp.write_bytes(data)

    return write


def frame_size_problem(width_px: int, height_px: int, frame: np.ndarray) -> str | None:
    """Why an image or calibration of width x height px does not fit the camera's frames
    (None when it does)."""
    fh, fw = frame.shape[:2]
    if (int(width_px), int(height_px)) == (fw, fh):
        return None
    return f"is {int(width_px)}x{int(height_px)} px but the camera's frames are {fw}x{fh} px"

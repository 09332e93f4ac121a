"""Robot telemetry of a trial (robot.csv): the insertion and rotation the robot measured over
time. The analysis reads the rotation at each frame's time to turn the angled tip's rest
curvature the way the wire was turned (see `rotated_material`)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import LumenForceError
from ..io.trial_files import ROBOT_COLUMNS


class TelemetryError(LumenForceError, ValueError):
    """A robot.csv that cannot be used; the message names the file, row and column."""


@dataclass(frozen=True)
class RobotTrack:
    """Telemetry samples, time ascending: t_s (n,), insertion_mm (n,), rotation_deg (n,)."""

    t_s: np.ndarray
    insertion_mm: np.ndarray
    rotation_deg: np.ndarray

    def rotation_at(self, t_s: float) -> float:
        """The rotation (deg) at time t_s: linear between samples, held beyond the ends."""
        return float(np.interp(t_s, self.t_s, self.rotation_deg))

    def insertion_at(self, t_s: float) -> float:
        """The insertion length (mm) at time t_s, as rotation_at."""
        return float(np.interp(t_s, self.t_s, self.insertion_mm))


def load_robot_track(path: Path) -> RobotTrack:
    """Read robot.csv (at least t_s, insertion_mm, rotation_deg; more columns are ignored)."""
    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in ROBOT_COLUMNS[:3] if c not in (reader.fieldnames or [])]
            if missing:
                raise TelemetryError(f"{path}: missing column(s) {', '.join(missing)} "
                                     f"(needs {', '.join(ROBOT_COLUMNS[:3])})")
            rows = []
            for line, row in enumerate(reader, start=2):
                values = []
                for column in ROBOT_COLUMNS[:3]:
                    try:
                        value = float(row[column])
                    except (TypeError, ValueError):
                        raise TelemetryError(f"{path}, line {line}: {column} = "
                                             f"{row[column]!r} is not a number") from None
                    if not math.isfinite(value):
                        raise TelemetryError(f"{path}, line {line}: {column} is not finite")
                    values.append(value)
                rows.append(values)
    except OSError as exc:
        raise TelemetryError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not rows:
        raise TelemetryError(f"{path}: no telemetry rows")
    data = np.array(rows)
    if np.any(np.diff(data[:, 0]) < 0):
        line = int(np.flatnonzero(np.diff(data[:, 0]) < 0)[0]) + 3
        raise TelemetryError(f"{path}, line {line}: t_s goes back in time")
    return RobotTrack(data[:, 0], data[:, 1], data[:, 2])

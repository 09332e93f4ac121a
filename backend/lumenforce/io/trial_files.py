"""The files of a recorded trial, shared by `simulate` (which writes them), `analyze` and the
service (which read and export them): the CSV columns, the cell format, a row-by-row CSV log
and the TRIAL.toml text.

CSV cells: integers as is, floats rounded to 10 significant digits in their shortest form
("0.1", "1e-05", "12.5"), strings as is, None/NaN as an empty cell. Every row is flushed
(optionally fsync'ed) so rows already written survive a later failure.
"""

from __future__ import annotations

import csv
import math
import numbers
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lumenforce.errors import LumenForceError

CONTACT_COLUMNS = ("frame", "t_s", "contact_id", "s_mm", "x_mm", "y_mm", "fx_N", "fy_N", "f_N",
                   "fn_N", "ft_N", "f_lo_N", "f_hi_N")
"""contacts.csv: one row per contact and frame (SI-ish units: s, mm, N); f_lo_N, f_hi_N: the
90 % interval of f_N (empty where unknown, and in a simulation's truth, which is exact)."""
FRAME_COLUMNS = ("frame", "t_s", "status", "length_mm", "tip_x_mm", "tip_y_mm", "n_contacts",
                 "max_f_N", "max_stress_MPa", "shape_rmse_mm", "shape_maxe_mm", "seconds")
"""frames.csv: one row per frame; status ok, suspect (forces shown, the model misses the
measured wire by more than the shape tolerance), no_wire, no_convergence, ..."""
SUSPECT = "suspect"
WITH_FORCES = ("ok", SUSPECT)  # statuses whose frames carry contact forces
ROBOT_COLUMNS = ("t_s", "insertion_mm", "rotation_deg", "insertion_mm_s", "rotation_deg_s")
"""robot.csv: one row per telemetry sample (s, mm, deg, mm/s, deg/s)."""
RESULTANT_BIAS_COLUMNS = ("bias_fx_N", "bias_fy_N", "bias_fz_N", "bias_tx_Nmm", "bias_ty_Nmm",
                          "bias_tz_Nmm")
RESULTANT_COLUMNS = ("t_s", "fx_N", "fy_N", "fz_N", "tx_Nmm", "ty_Nmm", "tz_Nmm",
                     *RESULTANT_BIAS_COLUMNS)
"""resultant.csv: the F/T sensor's samples (s, N, N*mm), tared, then the bias they were tared
by (raw = tared + bias; zeros: not tared; empty: recorded before the bias was stored)."""


class OutputError(LumenForceError, OSError):
    """An output file that cannot be written; the message names the file."""


def format_cell(value: Any) -> str:
    """One CSV cell: '' for None/NaN, ints plain, floats to 10 significant digits, shortest."""
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return str(int(value))
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        x = float(value)
        if math.isnan(x):
            return ""
        return repr(float(f"{x:.10g}")) if math.isfinite(x) else ("inf" if x > 0 else "-inf")
    return str(value)


class CsvLog:
    """CSV file written one row at a time: header at open, each ``write`` flushed.

    ``write`` takes a mapping (missing columns -> empty cell; unknown keys -> KeyError) or a
    sequence of len(columns) values. Use as a context manager or call ``close()``.
    """

    def __init__(self, path: str | Path, columns: Sequence[str], fsync: bool = False) -> None:
        self.path, self.columns, self.fsync = Path(path), tuple(columns), fsync
        self.rows = 0
        try:
            self._fh = open(self.path, "w", encoding="utf-8", newline="")
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write ({exc.strerror or exc})") from None
        self._writer = csv.writer(self._fh, lineterminator="\n")
        self._emit(self.columns)

    def _emit(self, cells: Sequence[str]) -> None:
        try:
            self._writer.writerow(cells)
            self._fh.flush()
            if self.fsync:
                os.fsync(self._fh.fileno())
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write ({exc.strerror or exc})") from None

    def write(self, row: Mapping[str, Any] | Sequence[Any]) -> None:
        """Append one row (see the class docstring)."""
        if isinstance(row, Mapping):
            unknown = set(row) - set(self.columns)
            if unknown:
                raise KeyError(f"{self.path}: unknown column(s) {sorted(unknown)}")
            values = [row.get(c) for c in self.columns]
        else:
            values = list(row)
            if len(values) != len(self.columns):
                raise ValueError(f"{self.path}: row has {len(values)} values, "
                                 f"expected {len(self.columns)}")
        self._emit([format_cell(v) for v in values])
        self.rows += 1

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> CsvLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()



def trial_toml(mm_per_px: float, base_px: tuple[float, float], profile: str = "stiff-035",
               roadmap: str = "first_frame", contact: str = "wall", diameter_mm: float = 0.89,
               header: str = "", telemetry: str | None = None,
               contact_distance_px: float = 3.0, ei_tolerance: float | None = None) -> str:
    """The text of a TRIAL.toml with a scale calibration (what simulate and tests write);
    ei_tolerance None: the default's."""
    robot = "" if telemetry is None else f'[robot]\ntelemetry = "{telemetry}"\n'
    tolerance = "" if ei_tolerance is None else f"ei_tolerance = {ei_tolerance}\n"
    return f"""{header}[calibration]
mm_per_px = {mm_per_px}
[base]
point_px = [{base_px[0]:.3f}, {base_px[1]:.3f}]
[guidewire]
profile = "{profile}"
diameter_mm = {diameter_mm}
{tolerance}[segmentation]
wire_polarity = "dark"
wire_threshold = "otsu"
contact_distance_px = {contact_distance_px}
roadmap = "{roadmap}"
[model]
contact = "{contact}"
{robot}"""

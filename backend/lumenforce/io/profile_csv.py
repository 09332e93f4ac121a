"""CSV adapters for three-point-bending test tables and EI profiles.

Bending test CSV (one row per test; header names case-insensitive, extra columns ignored)::

    position_from_tip_mm,span_mm,force_N,deflection_mm[,trial]

EI profile CSV (written by :func:`write_ei_profile_csv`; readers need only the first two)::

    distance_from_tip_mm,ei_Nmm2,ei_std_Nmm2,n_trials

Blank lines and lines starting with ``#`` are skipped. Errors are :class:`CsvFormatError`
(a ValueError) carrying the file, the 1-based line number and the column name.
"""

from __future__ import annotations

import csv
import math
from os import PathLike
from pathlib import Path

import numpy as np

from lumenforce.core import limits
from lumenforce.core.bending import BendingProfile, BendingTests, ei_from_bending
from lumenforce.core.fem.profile import tip_table_problem
from lumenforce.errors import LumenForceError

BENDING_COLUMNS = ("position_from_tip_mm", "span_mm", "force_N", "deflection_mm")
EI_COLUMNS = ("distance_from_tip_mm", "ei_Nmm2", "ei_std_Nmm2", "n_trials")

StrPath = str | PathLike[str]


class CsvFormatError(LumenForceError, ValueError):
    """Malformed CSV content; ``path``, ``line`` (1-based or None) and ``column`` (or None)."""

    def __init__(self, path: StrPath, line: int | None, column: str | None, message: str):
        self.path, self.line, self.column, self.reason = str(path), line, column, message
        where = self.path if line is None else f"{self.path}:{line}"
        col = f" column {column!r}:" if column else ""
        super().__init__(f"{where}:{col} {message}")


def _read_table(path: StrPath, required: tuple[str, ...]) -> tuple[dict[str, int], list]:
    """Return ({lower-case column name: index}, [(line_no, cells), ...]) of the data rows."""
    rows: list[tuple[int, list[str]]] = []
    header: dict[str, int] | None = None
    header_line = 0
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            reader = csv.reader(fh)
            for cells in reader:
                line = reader.line_num
                if not any(c.strip() for c in cells) or cells[0].lstrip().startswith("#"):
                    continue
                if header is None:
                    header, header_line = {}, line
                    for i, name in enumerate(c.strip().lower() for c in cells):
                        if name and name in header:
                            raise CsvFormatError(path, line, name, "duplicate column in header")
                        header.setdefault(name, i)
                    continue
                rows.append((line, cells))
    except UnicodeDecodeError:
        raise CsvFormatError(path, None, None, "not a UTF-8 text file") from None
    except csv.Error as exc:
        raise CsvFormatError(path, None, None, f"unreadable CSV ({exc})") from None
    if header is None:
        raise CsvFormatError(path, None, None, f"empty file; expected header {','.join(required)}")
    missing = [c for c in required if c.lower() not in header]
    if missing:
        found = ",".join(k for k in header if k)
        raise CsvFormatError(path, header_line, missing[0],
                             f"missing column(s) {', '.join(missing)}; header has: {found}")
    if not rows:
        raise CsvFormatError(path, None, None, "no data rows after the header")
    return header, rows


def _number(path: StrPath, line: int, cells: list[str], header: dict[str, int],
            column: str) -> float:
    idx = header[column.lower()]
    if idx >= len(cells) or not cells[idx].strip():
        raise CsvFormatError(path, line, column, "missing value")
    text = cells[idx].strip()
    try:
        value = float(text)
    except ValueError:
        raise CsvFormatError(path, line, column, f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise CsvFormatError(path, line, column, f"not a finite number: {text!r}")
    return value


def read_bending_csv(path: StrPath) -> BendingTests:
    """Read a bending test table; validates position >= 0 and span, force, deflection > 0."""
    header, rows = _read_table(path, BENDING_COLUMNS)
    out: dict[str, list[float]] = {c: [] for c in BENDING_COLUMNS}
    for line, cells in rows:
        for col in BENDING_COLUMNS:
            v = _number(path, line, cells, header, col)
            if col == "position_from_tip_mm" and v < 0:
                raise CsvFormatError(path, line, col, f"negative distance from tip: {v!r}")
            if col != "position_from_tip_mm" and v <= 0:
                raise CsvFormatError(path, line, col, f"must be > 0, got {v!r}")
            out[col].append(v)
    return BendingTests(*(np.array(out[c], dtype=float) for c in BENDING_COLUMNS))


def write_ei_profile_csv(path: StrPath, profile: BendingProfile) -> None:
    """Write ``distance_from_tip_mm,ei_Nmm2,ei_std_Nmm2,n_trials`` (floats round-trip exactly)."""
    with open(path, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(EI_COLUMNS)
        for d, m, s, n in zip(profile.distance_from_tip_mm, profile.ei_mean_Nmm2,
                              profile.ei_std_Nmm2, profile.n_trials, strict=True):
            w.writerow([repr(float(d)), repr(float(m)), repr(float(s)), int(n)])


def read_ei_profile_csv(path: StrPath) -> list[list[float]]:
    """Read an EI profile -> [[distance_from_tip_mm, EI_Nmm2], ...] sorted by distance.

    Needs columns ``distance_from_tip_mm`` and ``ei_Nmm2`` (case-insensitive, so ``EI_Nmm2``
    works); others are ignored. Validates distance >= 0, EI > 0, both within their physical
    bounds (core.limits). Two rows at one distance are a step of EI there (the tip side
    first; the file must then be in non-decreasing distance order); three are refused.
    """
    dcol, ecol = EI_COLUMNS[0], EI_COLUMNS[1]
    header, rows = _read_table(path, (dcol, ecol))
    table: list[tuple[float, float, int]] = []
    for line, cells in rows:
        d = _number(path, line, cells, header, dcol)
        ei = _number(path, line, cells, header, ecol)
        if d < 0:
            raise CsvFormatError(path, line, dcol, f"negative distance from tip: {d!r}")
        if ei <= 0:
            raise CsvFormatError(path, line, ecol, f"EI must be > 0, got {ei!r}")
        for value, col, bound in ((d, dcol, limits.DISTANCE_FROM_TIP_MM),
                                  (ei, ecol, limits.EI_NMM2)):
            if not bound.contains(value):
                raise CsvFormatError(path, line, col,
                                     f"must be in {bound.describe()}, got {value!r}")
        table.append((d, ei, line))
    problem = tip_table_problem([d for d, _, _ in table], lambda j: f"line {table[j][2]}")
    if problem is not None:
        raise CsvFormatError(path, table[problem[0]][2], dcol, problem[1])
    table.sort(key=lambda r: r[0])  # stable: the two rows of a step keep their order
    return [[d, ei] for d, ei, _ in table]


def read_ei_spread(path: StrPath) -> float | None:
    """The relative half-width of the 90 % range of the mean EI that an `ei-from-bending`
    profile carries (its ei_std_Nmm2 over sqrt(n_trials), at the position where it is
    largest relative to EI), or None for a profile without them (or single trials)."""
    header, rows = _read_table(path, (EI_COLUMNS[0], EI_COLUMNS[1]))
    if EI_COLUMNS[2].lower() not in header or EI_COLUMNS[3].lower() not in header:
        return None
    worst: float | None = None
    for line, cells in rows:
        ei = _number(path, line, cells, header, EI_COLUMNS[1])
        std = _number(path, line, cells, header, EI_COLUMNS[2])
        n = _number(path, line, cells, header, EI_COLUMNS[3])
        if n >= 2 and std >= 0 and ei > 0:
            spread = 1.6448536269514722 * std / math.sqrt(n) / ei  # z of a central 90 %
            worst = spread if worst is None else max(worst, spread)
    return worst


def run_ei_from_bending(test_csv: StrPath, out_csv: StrPath) -> BendingProfile:
    """Read bending tests from ``test_csv``, compute the EI profile, write it to ``out_csv``."""
    profile = ei_from_bending(*read_bending_csv(test_csv))
    write_ei_profile_csv(Path(out_csv), profile)
    return profile

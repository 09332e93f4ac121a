"""The solver case schema: validation of the public case dict into a typed, checked BeamCase."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...errors import CaseError
from .. import limits
from ..limits import Bound
from .profile import tip_table_problem

NITINOL_E_MPA = 4.0e4  # N/mm^2; nitinol core, mid-range of the austenite/martensite moduli
DEFAULT_DIAMETER_MM = 0.89  # 0.035 inch guidewire
DEFAULT_ELEMENTS = 100
MAX_ELEMENTS = 20000

_KEYS = {"length_mm", "elements", "ei_profile", "ea_N", "kga_N", "diameter_mm", "rest_curvature",
         "loads", "prescribed", "contacts", "initial"}


@dataclass(frozen=True)
class WarmStart:
    """An earlier solution to start Newton from (warm start): its shape (n, 4) [s_mm, x_mm,
    y_mm, phi_rad] in the base frame (any mesh or length; checked where it is resampled,
    `start.warm_state`) and its contact forces (k, 2) [fx_N, fy_N], None when unknown."""

    shape: np.ndarray
    contact_f_N: np.ndarray | None = None

    @classmethod
    def of(cls, initial: dict[str, Any]) -> WarmStart:
        """From an earlier result dict (the contract's "initial"); contact forces that are
        missing or malformed only cost the multipliers' warm start."""
        try:
            shape = np.asarray(initial["shape"], dtype=float)  # list of rows, or (n, 4) array
        except (KeyError, TypeError, ValueError) as exc:
            raise CaseError("initial.shape", "must be the 'shape' list [[s, x, y, phi], ...] of "
                            "an earlier result") from exc
        forces = initial.get("contact_forces")
        f_N = None
        if isinstance(forces, list):
            try:
                f_N = np.array([[c["fx_N"], c["fy_N"]] for c in forces],
                               dtype=float).reshape(-1, 2)
            except (KeyError, TypeError, ValueError):
                f_N = None
            if f_N is not None and not np.all(np.isfinite(f_N)):
                f_N = None
        return cls(shape, f_N)

    def multipliers(self, normals: np.ndarray) -> np.ndarray:
        """Start multipliers for contacts with these unit normals (k, 2): the earlier normal
        forces when it had as many contacts, else zeros."""
        f_N = self.contact_f_N
        if f_N is None or len(f_N) != len(normals):
            return np.zeros(len(normals))
        return np.einsum("ij,ij->i", f_N, normals)


@dataclass(frozen=True)
class BeamCase:
    """A validated case. Arrays: loads (k, 3) [s, fx, fy]; prescribed (k, 3) [s, x, y];
    contacts (k, 5) [s_guess, x, y, nx, ny] with unit normals; profiles (k, 2) by tip distance;
    contact_held (k,): contacts whose touching point is held at s_guess (no sliding);
    initial: the warm start, if any. Built by parse_case from a case dict, or directly from
    arrays the caller trusts (the inverse: `model_prep.build_case`)."""

    length_mm: float
    elements: int
    ei_profile: np.ndarray
    ea_N: float
    kga_N: float | None
    diameter_mm: float
    rest_curvature: np.ndarray | None
    loads: np.ndarray
    prescribed: np.ndarray
    contacts: np.ndarray
    initial: WarmStart | None
    contact_held: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


def _is_number(value: Any) -> bool:
    """A real number (Python or numpy), not a bool."""
    kind = type(value)
    if kind is float or kind is int:
        return True
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _number(value: Any, field: str, *, positive: bool = False, allow_zero: bool = True,
            bound: Bound | None = None) -> float:
    if not _is_number(value):
        raise CaseError(field, f"must be a number, got {type(value).__name__} {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise CaseError(field, f"must be finite, got {value!r}")
    if positive and (x < 0 or (x == 0 and not allow_zero)):
        raise CaseError(field, f"must be > 0, got {value!r}")
    if bound is not None:
        _check_bound(x, field, bound)
    return x


def _check_bound(x: float, field: str, bound: Bound) -> None:
    if not bound.contains(x):
        raise CaseError(field, f"must be in {bound.describe()}, got {x:g}")


def _table(value: Any, field: str, *, positive_values: bool, bound: Bound) -> np.ndarray:
    """A [[distance_from_tip_mm, value], ...] table, validated and sorted by distance; two rows
    at one distance are a step (`profile.tip_table_problem`).
    (Plain Python: for the few rows of a profile it is several times faster than numpy.)"""
    if not isinstance(value, list | tuple) or len(value) == 0:
        raise CaseError(field, "must be a non-empty list of [distance_from_tip_mm, value] pairs")
    rows = []
    for i, row in enumerate(value):
        if (not isinstance(row, list | tuple) or len(row) != 2
                or not all(_is_number(x) and math.isfinite(x) for x in row)):
            _explain_row_error(value, field)
        d, v = float(row[0]), float(row[1])
        if d < 0:
            raise CaseError(f"{field}[{i}][0]", f"distance from the tip must be >= 0, got {d}")
        if positive_values and v <= 0:
            raise CaseError(f"{field}[{i}][1]", f"EI must be > 0 N*mm^2, got {v}")
        _check_bound(d, f"{field}[{i}][0]", limits.DISTANCE_FROM_TIP_MM)
        _check_bound(v, f"{field}[{i}][1]", bound)
        rows.append((d, v))
    problem = tip_table_problem([r[0] for r in rows], lambda j: f"{field}[{j}]")
    if problem is not None:
        raise CaseError(f"{field}[{problem[0]}][0]", problem[1])
    rows.sort(key=lambda r: r[0])  # stable: the two rows of a step keep their order
    return np.array(rows, dtype=float)


def _explain_row_error(value: Any, field: str) -> None:
    """Raise the CaseError naming the first malformed row of a profile table."""
    for i, row in enumerate(value):
        if not isinstance(row, list | tuple) or len(row) != 2:
            raise CaseError(f"{field}[{i}]", f"must be a pair [distance_from_tip_mm, value], "
                            f"got {row!r}")
        _number(row[0], f"{field}[{i}][0]")
        _number(row[1], f"{field}[{i}][1]")
    raise CaseError(field, "must be a list of [distance_from_tip_mm, value] number pairs")


_POINT_BOUNDS = {"fx_N": limits.POINT_FORCE_N, "fy_N": limits.POINT_FORCE_N,
                 "x_mm": limits.COORDINATE_MM, "y_mm": limits.COORDINATE_MM}


def _points(value: Any, field: str, keys: tuple[str, ...], length_mm: float) -> np.ndarray:
    if value is None:
        return np.zeros((0, len(keys)))
    if not isinstance(value, list | tuple):
        raise CaseError(field, f"must be a list of objects with keys {', '.join(keys)}")
    rows = []
    for i, item in enumerate(value):
        if not isinstance(item, dict) or len(item) != len(keys):
            _explain_point_error(item, f"{field}[{i}]", keys)
        try:
            row = [item[k] for k in keys]
        except KeyError:
            _explain_point_error(item, f"{field}[{i}]", keys)
        for k, v in zip(keys, row, strict=True):
            if not (_is_number(v) and math.isfinite(v)):
                _number(v, f"{field}[{i}].{k}")
            if k in _POINT_BOUNDS:
                _check_bound(float(v), f"{field}[{i}].{k}", _POINT_BOUNDS[k])
        if not 0.0 < row[0] <= length_mm:
            raise CaseError(f"{field}[{i}].s_mm", f"must lie in (0, length_mm={length_mm}], "
                            f"got {row[0]}")
        rows.append([float(v) for v in row])
    s_sorted = sorted(r[0] for r in rows)
    for a, b in zip(s_sorted, s_sorted[1:], strict=False):
        if b - a <= 1e-9 * length_mm:
            raise CaseError(field, f"duplicate s_mm {a} mm")
    arr = np.array(rows, dtype=float).reshape(-1, len(keys))
    return arr


def _explain_point_error(item: Any, where: str, keys: tuple[str, ...]) -> None:
    if not isinstance(item, dict):
        raise CaseError(where, f"must be an object with keys {', '.join(keys)}")
    missing = [k for k in keys if k not in item]
    if missing:
        raise CaseError(where, f"missing key {missing[0]!r}")
    extra = sorted(set(item) - set(keys))
    raise CaseError(f"{where}.{extra[0]}", f"unknown key (expected {', '.join(keys)})")


def _held_flags(value: Any) -> tuple[Any, np.ndarray]:
    """The contacts without their optional "held" key, and the flags (False when absent): a
    held contact touches at its s_mm (the wire's end pressed into the wall), it does not
    slide to the wire's closest point."""
    if not isinstance(value, list | tuple):
        return value, np.zeros(0, bool)
    items, flags = [], []
    for i, item in enumerate(value):
        if isinstance(item, dict) and "held" in item:
            flag = item["held"]
            if not isinstance(flag, bool | np.bool_):
                raise CaseError(f"contacts[{i}].held", f"must be true or false, got {flag!r}")
            item = {k: v for k, v in item.items() if k != "held"}
            flags.append(bool(flag))
        else:
            flags.append(False)
        items.append(item)
    return items, np.array(flags, bool)


def parse_case(case: Any) -> BeamCase:
    """Validate a case dict (see the solve_case contract); raise CaseError naming the field."""
    if not isinstance(case, dict):
        raise CaseError("case", f"must be an object, got {type(case).__name__}")
    unknown = sorted(set(case) - _KEYS)
    if unknown:
        raise CaseError(unknown[0], f"unknown key (expected one of {', '.join(sorted(_KEYS))})")
    if "length_mm" not in case:
        raise CaseError("length_mm", "is required")
    if "ei_profile" not in case:
        raise CaseError("ei_profile", "is required")
    length = _number(case["length_mm"], "length_mm", positive=True, allow_zero=False,
                     bound=limits.WIRE_LENGTH_MM)
    elements = case.get("elements", DEFAULT_ELEMENTS)
    if elements is None:
        elements = DEFAULT_ELEMENTS
    if isinstance(elements, float) and elements.is_integer():
        elements = int(elements)  # 100.0 from a JSON writer that does not keep ints
    if isinstance(elements, bool) or not isinstance(elements, int) or not (
            1 <= elements <= MAX_ELEMENTS):
        raise CaseError("elements", f"must be an integer in [1, {MAX_ELEMENTS}], got {elements!r}")
    diameter = _number(case.get("diameter_mm", DEFAULT_DIAMETER_MM), "diameter_mm",
                       positive=True, allow_zero=False, bound=limits.DIAMETER_MM)
    ea_default = NITINOL_E_MPA * math.pi * diameter**2 / 4.0
    ea = case.get("ea_N")
    ea = ea_default if ea is None else _number(ea, "ea_N", positive=True, allow_zero=False,
                                               bound=limits.EA_N)
    kga = case.get("kga_N")
    if kga is not None:
        kga = _number(kga, "kga_N", positive=True, allow_zero=False, bound=limits.KGA_N)
    rest = case.get("rest_curvature")
    rest_table = None if rest is None else _table(rest, "rest_curvature", positive_values=False,
                                                  bound=limits.REST_CURVATURE_PER_MM)
    raw_contacts, held = _held_flags(case.get("contacts"))
    contacts = _points(raw_contacts, "contacts", ("s_mm", "x_mm", "y_mm", "nx", "ny"), length)
    norms = np.hypot(contacts[:, 3], contacts[:, 4])
    if np.any(norms < 1e-9):
        i = int(np.flatnonzero(norms < 1e-9)[0])
        raise CaseError(f"contacts[{i}]", "wall normal (nx, ny) must be nonzero")
    contacts[:, 3:] /= np.maximum(norms, 1e-300)[:, None]
    initial = case.get("initial")
    if initial is not None and not isinstance(initial, dict):
        raise CaseError("initial", "must be an earlier result object (with 'shape')")
    warm = None if initial is None else WarmStart.of(initial)
    return BeamCase(
        length_mm=length,
        elements=int(elements),
        ei_profile=_table(case["ei_profile"], "ei_profile", positive_values=True,
                          bound=limits.EI_NMM2),
        ea_N=ea,
        kga_N=kga,
        diameter_mm=diameter,
        rest_curvature=rest_table,
        loads=_points(case.get("loads"), "loads", ("s_mm", "fx_N", "fy_N"), length),
        prescribed=_points(case.get("prescribed"), "prescribed", ("s_mm", "x_mm", "y_mm"), length),
        contacts=contacts,
        initial=warm,
        contact_held=held,
    )

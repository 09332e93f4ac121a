"""ATI DAQ F/T calibration (.cal XML): the 6x6 gauge-volts -> wrench matrix, tare, saturation.

Pure (no hardware). The matrix is the file's `<UserAxis>` rows when present (CalFileVersion 1.1:
ATI's ready-to-use matrix, the BasicTransform already applied), else computed as the ATI C
library does for 1.0 files: ``TTM(BasicTransform) @ (Axis.values / Axis.scale)``, where
``TTM = [[R, 0], [R @ S(d), R]]`` and ``S(d) @ F = F x d`` (torque about the shifted origin).
Output units are always N and N*mm (the service's units), whatever the file's units.
``FT = M @ (V - bias)``; the bias is the mean of unloaded samples (`tare_bias`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lumenforce.devices.protocols import DeviceValueError

AXES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")

FORCE_TO_N = {"n": 1.0, "lb": 4.4482216152605, "lbf": 4.4482216152605, "klb": 4448.2216152605,
              "kn": 1000.0, "kg": 9.80665, "kgf": 9.80665, "g": 0.00980665, "gf": 0.00980665}
TORQUE_TO_NMM = {"n-m": 1000.0, "nm": 1000.0, "n-cm": 10.0, "n-mm": 1.0, "nmm": 1.0,
                 "lb-in": 112.98482933, "lbf-in": 112.98482933, "lb-ft": 1355.8179483,
                 "lbf-ft": 1355.8179483, "kg-cm": 98.0665, "kgf-cm": 98.0665,
                 "kg-m": 9806.65, "kgf-m": 9806.65, "g-cm": 0.0980665, "klb-in": 112984.82933}
DIST_TO_MM = {"m": 1000.0, "cm": 10.0, "mm": 1.0, "in": 25.4, "ft": 304.8}
ANGLE_TO_RAD = {"degrees": math.pi / 180.0, "degree": math.pi / 180.0, "deg": math.pi / 180.0,
                "radians": 1.0, "radian": 1.0, "rad": 1.0}


class CalFileError(DeviceValueError):
    """A malformed or unsupported .cal file; `field` names the file and the element/attribute."""


def rotation_matrix(rx: float, ry: float, rz: float) -> np.ndarray:
    """The ATI library's R (ftconfig.c TTM) for rotations in rad: coordinates in the rotated
    frame = R @ coordinates in the original frame."""
    cx, sx, cy, sy, cz, sz = (math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry),
                              math.cos(rz), math.sin(rz))
    return np.array([
        [cy * cz, sx * sy * cz + cx * sz, sx * sz - cx * sy * cz],
        [-cy * sz, -sx * sy * sz + cx * cz, sx * cz + cx * sy * sz],
        [sy, -sx * cy, cx * cy],
    ])


def transform_matrix(d_mm: tuple[float, float, float], r_rad: tuple[float, float, float]
                     ) -> np.ndarray:
    """The 6x6 wrench transform (forces N, torques N*mm) of a translation d (mm) then a
    rotation (rad), as the ATI library's TTM."""
    r = rotation_matrix(*r_rad)
    dx, dy, dz = d_mm
    c = np.array([[r[i, 2] * dy - r[i, 1] * dz, r[i, 0] * dz - r[i, 2] * dx,
                   r[i, 1] * dx - r[i, 0] * dy] for i in range(3)])
    out = np.zeros((6, 6))
    out[:3, :3] = r
    out[3:, :3] = c
    out[3:, 3:] = r
    return out


@dataclass(frozen=True, eq=False)
class AtiCalibration:
    """One calibration of an ATI DAQ F/T sensor. matrix: 6x6, gauge volts -> (Fx, Fy, Fz in N,
    Tx, Ty, Tz in N*mm); max_ft: rated range per axis in the same units; saturation_v: |V| at
    or above which a gauge counts as saturated (default 99 % of the output range)."""

    source: str
    serial: str
    body_style: str
    part_number: str
    cal_file_version: str
    index: int
    force_units: str
    torque_units: str
    dist_units: str
    matrix: np.ndarray
    matrix_source: str  # "UserAxis" or "Axis+BasicTransform"
    max_ft: tuple[float, float, float, float, float, float]
    output_range_v: float
    bipolar: bool
    hw_temp_comp: bool
    saturation_v: float

    @property
    def volts_range(self) -> tuple[float, float]:
        """(min, max) gauge output in V."""
        if self.bipolar:
            return (-self.output_range_v / 2.0, self.output_range_v / 2.0)
        return (0.0, self.output_range_v)

    def convert(self, volts: np.ndarray, bias_v: np.ndarray | None = None) -> np.ndarray:
        """Wrench(es) (..., 6) in N and N*mm of gauge volts (..., 6) minus the bias (V)."""
        v = np.asarray(volts, dtype=float)
        if v.shape[-1:] != (6,):
            raise DeviceValueError("volts", f"must have 6 gauges in the last axis, got {v.shape}")
        if bias_v is not None:
            v = v - np.asarray(bias_v, dtype=float)
        result: np.ndarray = v @ self.matrix.T
        return result

    def saturated(self, volts: np.ndarray) -> np.ndarray:
        """Per gauge (..., 6): True where |V| >= saturation_v (the F/T values are invalid)."""
        return np.asarray(np.abs(np.asarray(volts, dtype=float)) >= self.saturation_v)

    def over_range(self, ft: np.ndarray) -> np.ndarray:
        """Per axis (..., 6): True where |FT| exceeds the rated max of the file."""
        return np.asarray(np.abs(np.asarray(ft, dtype=float)) > np.asarray(self.max_ft))


def tare_bias(volts: np.ndarray) -> np.ndarray:
    """The bias (6,) in V: the mean of unloaded samples (N, 6), N >= 1, all finite."""
    v = np.asarray(volts, dtype=float)
    if v.ndim != 2 or v.shape[1] != 6 or v.shape[0] < 1:
        raise DeviceValueError("tare", f"needs (N >= 1, 6) unloaded samples, got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise DeviceValueError("tare", "unloaded samples contain NaN or inf")
    bias: np.ndarray = v.mean(axis=0)
    return bias


def _attr(el: ET.Element, where: str, name: str, default: str | None = None) -> str:
    value = el.get(name)
    if value is None:
        if default is not None:
            return default
        raise CalFileError(f"{where} {name}", "attribute missing")
    return value


def _float(el: ET.Element, where: str, name: str, default: str | None = None) -> float:
    raw = _attr(el, where, name, default)
    try:
        value = float(raw)
    except ValueError:
        raise CalFileError(f"{where} {name}", f"must be a number, got {raw!r}") from None
    if not math.isfinite(value):
        raise CalFileError(f"{where} {name}", f"must be finite, got {raw!r}")
    return value


def _values(el: ET.Element, where: str, n: int) -> list[float]:
    raw = _attr(el, where, "values")
    try:
        values = [float(x) for x in raw.split()]
    except ValueError:
        raise CalFileError(f"{where} values", f"must be numbers, got {raw.strip()!r}") from None
    if len(values) != n or not all(math.isfinite(x) for x in values):
        raise CalFileError(f"{where} values",
                           f"must be {n} finite numbers (one per gauge), got {raw.strip()!r}")
    return values


def _unit(table: dict[str, float], where: str, raw: str) -> float:
    try:
        return table[raw.strip().lower()]
    except KeyError:
        raise CalFileError(where, f"unknown unit {raw!r}; known: {', '.join(table)}") from None


def _rows(cal: ET.Element, tag: str, where: str, n: int) -> dict[str, ET.Element]:
    rows: dict[str, ET.Element] = {}
    for el in cal.findall(tag):
        name = _attr(el, f"{where} <{tag}>", "Name")
        if name not in AXES:
            raise CalFileError(f"{where} <{tag} Name={name!r}>",
                               f"unknown axis; expected one of {', '.join(AXES)}")
        if name in rows:
            raise CalFileError(f"{where} <{tag} Name={name!r}>", "axis given twice")
        rows[name] = el
    if rows and set(rows) != set(AXES):
        missing = [a for a in AXES if a not in rows]
        raise CalFileError(f"{where} <{tag}>", f"axes missing: {', '.join(missing)}")
    return rows


def parse_cal(text: str, index: int = 1, source: str = "<cal>",
              saturation_v: float | None = None) -> AtiCalibration:
    """The calibration number `index` (1-based) of a .cal XML text (CalFileError naming the
    file and element/attribute when it is malformed)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise CalFileError(source, f"not well-formed XML: {exc}") from None
    if root.tag != "FTSensor":
        raise CalFileError(f"{source}: <{root.tag}>", "the root element must be <FTSensor>")
    gauges = int(_float(root, f"{source}: <FTSensor>", "NumGages", "6"))
    if gauges != 6:
        raise CalFileError(f"{source}: <FTSensor> NumGages",
                           f"only 6-gauge sensors are supported, got {gauges}")
    cals = root.findall("Calibration")
    if not cals:
        raise CalFileError(f"{source}: <Calibration>", "element missing")
    if not 1 <= index <= len(cals):
        raise CalFileError(f"{source}: calibration index",
                           f"must be 1..{len(cals)} (1-based), got {index}")
    cal = cals[index - 1]
    where = f"{source}: <Calibration #{index}>"
    force_units = _attr(cal, where, "ForceUnits")
    torque_units = _attr(cal, where, "TorqueUnits")
    dist_units = _attr(cal, where, "DistUnits", "m")
    angle_units = _attr(cal, where, "AngleUnits", "degrees")
    f_conv = _unit(FORCE_TO_N, f"{where} ForceUnits", force_units)
    t_conv = _unit(TORQUE_TO_NMM, f"{where} TorqueUnits", torque_units)
    d_conv = _unit(DIST_TO_MM, f"{where} DistUnits", dist_units)
    a_conv = _unit(ANGLE_TO_RAD, f"{where} AngleUnits", angle_units)
    out_conv = np.array([f_conv] * 3 + [t_conv] * 3)
    output_range = _float(cal, where, "OutputRange", "20")
    if output_range <= 0:
        raise CalFileError(f"{where} OutputRange", f"must be > 0, got {output_range}")
    bipolar = _attr(cal, where, "OutputBipolar", "True").strip().lower() == "true"
    hw_temp = _attr(cal, where, "HWTempComp", "True").strip().lower() == "true"

    axes = _rows(cal, "Axis", where, gauges)
    users = _rows(cal, "UserAxis", where, gauges)
    if not axes and not users:
        raise CalFileError(f"{where} <Axis>", "six <Axis> (Fx..Tz) elements are required")
    max_src = users or axes
    max_ft = tuple(_float(max_src[a], f"{where} <{max_src[a].tag} Name={a!r}>", "max") * c
                   for a, c in zip(AXES, out_conv, strict=True))
    if users:
        m = np.array([_values(users[a], f"{where} <UserAxis Name={a!r}>", gauges)
                      for a in AXES]) * out_conv[:, None]
        matrix_source = "UserAxis"
    else:
        basic = []
        for a in AXES:
            w = f"{where} <Axis Name={a!r}>"
            scale = _float(axes[a], w, "scale")
            if scale == 0.0:
                raise CalFileError(f"{w} scale", "must not be 0")
            basic.append(np.array(_values(axes[a], w, gauges)) / scale)
        basic_out = np.array(basic) * out_conv[:, None]
        bt = cal.find("BasicTransform")
        if bt is None:
            d_mm, r_rad = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        else:
            w = f"{where} <BasicTransform>"
            dx, dy, dz = (_float(bt, w, k, "0") * d_conv for k in ("Dx", "Dy", "Dz"))
            rx, ry, rz = (_float(bt, w, k, "0") * a_conv for k in ("Rx", "Ry", "Rz"))
            d_mm, r_rad = (dx, dy, dz), (rx, ry, rz)
        m = transform_matrix(d_mm, r_rad) @ basic_out
        matrix_source = "Axis+BasicTransform"
    if saturation_v is None:
        saturation_v = 0.99 * (output_range / 2.0 if bipolar else output_range)
    elif not (math.isfinite(saturation_v) and saturation_v > 0):
        raise DeviceValueError("saturation_v", f"must be > 0, got {saturation_v}")
    fx, fy, fz, tx, ty, tz = (float(v) for v in max_ft)
    return AtiCalibration(
        source=source, serial=root.get("Serial", ""), body_style=root.get("BodyStyle", ""),
        part_number=cal.get("PartNumber", ""),
        cal_file_version=root.get("CalFileVersion", "1.0"), index=index,
        force_units=force_units, torque_units=torque_units, dist_units=dist_units,
        matrix=m, matrix_source=matrix_source, max_ft=(fx, fy, fz, tx, ty, tz),
        output_range_v=output_range, bipolar=bipolar, hw_temp_comp=hw_temp,
        saturation_v=float(saturation_v))


def load_cal(path: Path, index: int = 1, saturation_v: float | None = None) -> AtiCalibration:
    """parse_cal of a file (CalFileError naming the path when it cannot be read)."""
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise CalFileError(str(path), f"cannot read the calibration file: {exc.strerror}"
                           ) from None
    return parse_cal(text, index, str(path), saturation_v)

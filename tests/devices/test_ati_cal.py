"""ATI .cal parsing and conversion against independent computations."""

from __future__ import annotations

import numpy as np
import pytest

from lumenforce.devices.ati_cal import CalFileError, load_cal, parse_cal, tare_bias

AXES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
RNG = np.random.default_rng(7)
RAW = RNG.normal(0.0, 5.0, (6, 6))  # Axis values
SCALE = np.array([2.0, 2.5, 1.5, 40.0, 50.0, 45.0])


def _rows(tag: str, m: np.ndarray, maxes: tuple[float, ...], scale: np.ndarray | None) -> str:
    out = []
    for i, name in enumerate(AXES):
        values = " ".join(f"{v:.10g}" for v in m[i])
        extra = f' scale="{scale[i]:.10g}"' if scale is not None else ""
        out.append(f'<{tag} Name="{name}" values=" {values} " max="{maxes[i]}"{extra}/>')
    return "\n".join(out)


def cal_xml(version: str = "1.0", transform: str = 'Dx="0" Dy="0" Dz="0.005" Rx="0" Ry="0" '
            'Rz="0"', user: np.ndarray | None = None, units: str = 'ForceUnits="N" '
            'TorqueUnits="N-m" DistUnits="m"', extra_cal: str = "") -> str:
    maxes = (20, 20, 60, 1, 1, 1)
    body = _rows("Axis", RAW, maxes, SCALE)
    if user is not None:
        body += "\n" + _rows("UserAxis", user, maxes, None)
    return f"""<?xml version="1.0" encoding="utf-8"?>
<!-- comment -->
<FTSensor Serial="FT1" BodyStyle="Mini40" Family="DAQ" NumGages="6" CalFileVersion="{version}">
<Calibration PartNumber="SI-20-1" {units} OutputRange="20" OutputBipolar="True" HWTempComp="True">
{body}
<BasicTransform {transform}/>
</Calibration>{extra_cal}
</FTSensor>"""


def expected_matrix(d_m: np.ndarray, rz_deg: float = 0.0) -> np.ndarray:
    """Independent: F' = R F, T' = R (T + F x d) in N and N*mm, R the passive z rotation."""
    basic = RAW / SCALE[:, None]
    basic = basic * np.array([1, 1, 1, 1000, 1000, 1000])[:, None]  # N-m -> N*mm
    c, s = np.cos(np.radians(rz_deg)), np.sin(np.radians(rz_deg))
    r = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    d_mm = d_m * 1000.0
    cols = []
    for j in range(6):
        f, t = basic[:3, j], basic[3:, j]
        cols.append(np.concatenate([r @ f, r @ (t + np.cross(f, d_mm))]))
    return np.array(cols).T


def test_v10_matrix_is_computed_from_axis_scale_and_transform() -> None:
    cal = parse_cal(cal_xml())
    assert cal.matrix_source == "Axis+BasicTransform"
    np.testing.assert_allclose(cal.matrix, expected_matrix(np.array([0, 0, 0.005])), atol=1e-9)
    assert cal.max_ft == (20, 20, 60, 1000, 1000, 1000)
    v = RNG.normal(0, 1, 6)
    np.testing.assert_allclose(cal.convert(v), expected_matrix(np.array([0, 0, 0.005])) @ v)


def test_rotation_and_translation_together() -> None:
    cal = parse_cal(cal_xml(transform='Dx="0.001" Dy="-0.002" Dz="0.003" Rz="90"'))
    np.testing.assert_allclose(cal.matrix, expected_matrix(np.array([0.001, -0.002, 0.003]),
                                                           90.0), atol=1e-9)


def test_v11_user_axis_wins_and_units_convert() -> None:
    user = RNG.normal(0, 3, (6, 6))
    cal = parse_cal(cal_xml("1.1", user=user, units='ForceUnits="lbf" TorqueUnits="lbf-in" '
                            'DistUnits="in"'))
    assert cal.matrix_source == "UserAxis"
    conv = np.array([4.4482216152605] * 3 + [4.4482216152605 * 25.4] * 3)
    np.testing.assert_allclose(cal.matrix, user * conv[:, None], rtol=1e-8)


def test_v11_user_axis_equals_computed_matrix_of_the_same_file() -> None:
    computed = parse_cal(cal_xml()).matrix / np.array([1, 1, 1, 1000, 1000, 1000])[:, None]
    cal = parse_cal(cal_xml("1.1", user=computed))
    np.testing.assert_allclose(cal.matrix, parse_cal(cal_xml()).matrix, rtol=1e-7, atol=1e-7)


def test_calibration_index_is_one_based(tmp_path) -> None:
    second = ('\n<Calibration PartNumber="SI-40-2" ForceUnits="N" TorqueUnits="N-mm">'
              + _rows("Axis", np.eye(6), (40, 40, 120, 2000, 2000, 2000), np.ones(6))
              + "</Calibration>")
    path = tmp_path / "FT1.cal"
    path.write_text(cal_xml(extra_cal=second))
    assert load_cal(path, 1).part_number == "SI-20-1"
    cal2 = load_cal(path, 2)
    assert cal2.part_number == "SI-40-2"
    np.testing.assert_allclose(cal2.matrix, np.eye(6))
    with pytest.raises(CalFileError, match="1..2"):
        load_cal(path, 3)


def test_tare_and_saturation() -> None:
    cal = parse_cal(cal_xml())
    bias = np.array([0.1, -0.2, 0.3, 0.05, 0.0, -0.1])
    unloaded = bias + RNG.normal(0, 0.001, (500, 6))
    b = tare_bias(unloaded)
    np.testing.assert_allclose(b, bias, atol=3e-4)
    np.testing.assert_allclose(cal.convert(bias, b), 0.0, atol=0.05)
    assert cal.saturation_v == pytest.approx(9.9)
    sat = cal.saturated(np.array([0, 9.95, -9.99, 9.8, 0, -10]))
    assert sat.tolist() == [False, True, True, False, False, True]
    assert parse_cal(cal_xml(), saturation_v=9.5).saturated(np.full(6, 9.6)).all()
    with pytest.raises(ValueError, match="tare"):
        tare_bias(np.zeros((0, 6)))


@pytest.mark.parametrize(("text", "match"), [
    ("<FTSensor", "not well-formed"),
    ("<Other/>", "root element"),
    ('<FTSensor NumGages="6"/>', "<Calibration>"),
    (cal_xml().replace('ForceUnits="N" ', ""), "ForceUnits: attribute missing"),
    (cal_xml().replace('ForceUnits="N"', 'ForceUnits="parsec"'), "unknown unit"),
    (cal_xml().replace('Name="Tz"', 'Name="Tq"'), "Tq"),
    (cal_xml().replace('scale="2"', 'scale="abc"'), r"Axis Name='Fx'> scale"),
    (cal_xml().replace('Dz="0.005"', 'Dz="x"'), "BasicTransform> Dz"),
])
def test_malformed_files_name_the_element(text: str, match: str) -> None:
    with pytest.raises(CalFileError, match=match):
        parse_cal(text, source="bad.cal")


def test_values_with_wrong_count_are_refused() -> None:
    text = cal_xml()
    start = text.index('values="', text.index('Name="Fy"'))
    bad = text[:start] + 'values=" 1 2 3 "' + text[text.index(" max=", start):]
    with pytest.raises(CalFileError, match=r"Axis Name='Fy'> values: must be 6"):
        parse_cal(bad)


def test_unreadable_file_names_path(tmp_path) -> None:
    with pytest.raises(CalFileError, match="nope.cal"):
        load_cal(tmp_path / "nope.cal")

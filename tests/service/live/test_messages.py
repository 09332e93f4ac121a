"""Message builders: the solver's stress profile against analytic ones, decimation, the
contact-sum sign, no NaN."""

import json
import math

import numpy as np
import pytest

from lumenforce.analysis.pipeline import FrameResult
from lumenforce.core.fem import parse_case
from lumenforce.core.fem.solve import solve_beam
from lumenforce.devices.protocols import FTSample, RobotTelemetry
from lumenforce.service import messages as msg


def _cantilever(load: dict, **fields) -> tuple[object, np.ndarray]:
    """The solver's result for a clamped wire under a tip load, and its frame message's
    stress profile (as the live loop sends FrameResult.stress_MPa)."""
    case = {"length_mm": 100.0, "ei_profile": [[0.0, 1232.0]], "ea_N": 1e7, "diameter_mm": 0.89,
            "loads": [load], **fields}
    solved = solve_beam(parse_case(case))
    result = FrameResult(0, 0.0, "ok", max_stress_MPa=solved.max_stress_MPa,
                         stress_MPa=solved.stress_MPa)
    m = msg.frame_message(result, captured_unix_s=1.0, latency_ms=2.0, centerline_mm=None,
                          stress=result.stress_MPa, over_limit=False, recording_trial=None)
    sent = np.array(m["stress_MPa"])
    np.testing.assert_allclose(sent, solved.stress_MPa, atol=5e-4)  # rounded to 0.001
    assert m["max_stress_MPa"] == pytest.approx(sent[:, 1].max(), abs=5e-4)
    return solved, sent


def test_stress_along_a_cantilever_under_a_tip_load_is_f_times_the_lever_arm():
    # small deflection (0.3 mm): M(s) = F (L - s), stress = M (d/2) / I, I = pi d^4 / 64
    force, length, d = 1e-3, 100.0, 0.89
    solved, _ = _cantilever({"s_mm": length, "fx_N": 0.0, "fy_N": force})
    s = solved.stress_MPa[:, 0]
    expected = force * (length - s) * (d / 2) / (math.pi * d**4 / 64)
    np.testing.assert_allclose(solved.stress_MPa[:, 1], expected, rtol=1e-4,
                               atol=1e-6 * expected.max())
    assert solved.max_stress_MPa == pytest.approx(expected[0], rel=1e-4)  # at the clamp


def test_stress_of_a_curved_wire_in_large_deflection_is_the_tip_force_moment():
    # a wire with a rest curvature (radius 40 mm) is unstressed at rest...
    d, inertia = 0.89, math.pi * 0.89**4 / 64
    rest = {"rest_curvature": [[0.0, 1 / 40.0]]}
    unloaded, _ = _cantilever({"s_mm": 100.0, "fx_N": 0.0, "fy_N": 0.0}, **rest)
    assert np.abs(unloaded.stress_MPa[:, 1]).max() < 1e-6
    # ...and under a tip force F that bends it by tens of mm, statics on the deformed shape:
    # M(s) = (P_tip - P(s)) x F, whatever the curvature (to ~2e-5 of the peak: the elements'
    # bowing term couples their axial force into the nodal moments, O(h^2))
    fx, fy = 0.1, -0.25
    solved, _ = _cantilever({"s_mm": 100.0, "fx_N": fx, "fy_N": fy}, **rest)
    xy = solved.shape[:, 1:3]
    assert math.dist(xy[-1], unloaded.shape[-1, 1:3]) > 10.0
    lever = xy[-1] - xy
    moment = lever[:, 0] * fy - lever[:, 1] * fx
    np.testing.assert_allclose(solved.stress_MPa[:, 1], np.abs(moment) * (d / 2) / inertia,
                               rtol=1e-5, atol=5e-5 * solved.max_stress_MPa)


def test_decimate_keeps_ends_and_spacing():
    pts = np.column_stack([np.linspace(0, 10, 101), np.zeros(101)])
    out = msg.decimate_polyline(pts, 1.0)
    assert out[0, 0] == 0.0 and out[-1, 0] == 10.0
    np.testing.assert_allclose(np.diff(out[:, 0]), 1.0, atol=1e-9)


def test_contact_sum_is_the_force_on_the_phantom():
    contacts = [{"fx_N": 0.1, "fy_N": -0.2}, {"fx_N": 0.05, "fy_N": 0.0}]
    assert msg.contact_sum(contacts) == (-0.15000000000000002, 0.2)


def test_a_frame_without_wire_is_valid_json_with_nulls():
    result = FrameResult(3, 0.1, "no_wire")
    m = msg.frame_message(result, captured_unix_s=1.0, latency_ms=2.0, centerline_mm=None,
                          stress=None, over_limit=False, recording_trial=None)
    text = json.dumps(m, allow_nan=False)
    assert m["max_f_N"] is None and m["tip_mm"] is None and m["sum_fx_N"] is None
    assert '"type": "frame"' in text
    row = msg.frame_row(result, 2.0)
    assert row["length_mm"] is None and row["n_contacts"] is None


def test_ft_robot_and_alarm_messages():
    ft = msg.ft_message(FTSample(1.0, 0.3, 0.4, 0.0, 1.0, 2.0, 3.0))
    assert ft["f_N"] == 0.5 and ft["tz_Nmm"] == 3.0
    assert msg.resultant_row(FTSample(1.0, 0.3, 0.4, 0.0, 1.0, 2.0, 3.0))["fy_N"] == 0.4
    # tared by a bias: the message keeps the raw magnitude beside, the row the bias used
    bias = (0.6, 0.8, 0.0, 0.1, 0.2, 0.3)
    tared = msg.ft_message(FTSample(1.0, 0.0, 0.0, 0.12, 0.0, 0.0, 0.0), bias, 1700.25)
    assert tared["f_N"] == pytest.approx(0.12) and tared["bias_f_N"] == pytest.approx(1.0)
    assert tared["raw_f_N"] == pytest.approx(math.sqrt(1.0 + 0.12**2))
    assert tared["tared_unix_s"] == 1700.25 and ft["tared_unix_s"] is None
    row = msg.resultant_row(FTSample(1.0, 0.3, 0.4, 0.0, 1.0, 2.0, 3.0), bias)
    assert (row["fx_N"], row["bias_fx_N"], row["bias_tz_Nmm"]) == (0.3, 0.6, 0.3)
    tel = RobotTelemetry(2.0, 10.0, 45.0, 1.0, 0.0, "moving")
    robot = msg.robot_message(tel, {"estop": True})
    assert robot["estop"] is True and robot["jog_active"] is False
    assert msg.robot_row(tel) == {"t_s": 2.0, "insertion_mm": 10.0, "rotation_deg": 45.0,
                                  "insertion_mm_s": 1.0, "rotation_deg_s": 0.0,
                                  "state": "moving"}
    alarm = msg.alarm_message("device", True, "camera failed", 5.0, "camera")
    assert alarm["device"] == "camera" and alarm["active"] is True


def test_image_message_scales_mm_per_px_with_the_downscale():
    img = np.zeros((1080, 1920), np.uint8)
    m = msg.image_message(4, img, width_px=640, quality=70, mm_per_px=(0.2, 0.2))
    assert (m["width"], m["height"]) == (640, 360)
    assert math.isclose(m["mm_per_px_x"], 0.6) and math.isclose(m["mm_per_px_y"], 0.6)


def _contact(contact_id: int, f_N: float, lo: float, hi: float) -> dict:
    return {"contact_id": contact_id, "s_mm": 20.0 * contact_id, "x_mm": 1.0, "y_mm": 2.0,
            "fx_N": f_N, "fy_N": 0.0, "f_N": f_N, "fn_N": f_N, "ft_N": 0.0, "f_lo_N": lo,
            "f_hi_N": hi, "point_px": (5, 6)}


def test_frame_message_carries_the_contacts_intervals_and_the_largest_ones():
    contacts = [_contact(0, 0.05, 0.04, 0.07), _contact(1, 0.2, 0.15, 0.26),
                _contact(2, 0.1, math.nan, math.nan)]
    result = FrameResult(5, 0.5, "ok", length_mm=80.0, tip_mm=(1.0, 2.0), contacts=contacts,
                         max_f_N=0.2)
    m = msg.frame_message(result, captured_unix_s=1.0, latency_ms=2.0, centerline_mm=None,
                          stress=None, over_limit=False, recording_trial=3)
    json.dumps(m, allow_nan=False)  # NaN goes out as null
    assert [(c["id"], c["f_lo_N"], c["f_hi_N"]) for c in m["contacts"]] == [
        (0, 0.04, 0.07), (1, 0.15, 0.26), (2, None, None)]
    assert (m["max_f_N"], m["max_f_lo_N"], m["max_f_hi_N"]) == (0.2, 0.15, 0.26)
    # the largest contact without an interval: the frame's interval is unknown too
    unknown = FrameResult(6, 0.6, "ok", contacts=[_contact(0, 0.05, 0.04, 0.07),
                                                  _contact(1, 0.3, math.nan, math.nan)],
                          max_f_N=0.3)
    m = msg.frame_message(unknown, captured_unix_s=1.0, latency_ms=2.0, centerline_mm=None,
                          stress=None, over_limit=False, recording_trial=None)
    assert (m["max_f_lo_N"], m["max_f_hi_N"]) == (None, None)
    # the recorder's rows: the interval as given, NaN -> None
    rows = msg.contact_rows(result)
    assert [(r["contact_id"], r["f_lo_N"], r["f_hi_N"]) for r in rows] == [
        (0, 0.04, 0.07), (1, 0.15, 0.26), (2, None, None)]
    assert "point_px" not in rows[0] and (rows[0]["frame"], rows[0]["t_s"]) == (5, 0.5)


def test_a_frame_without_contacts_has_no_interval():
    for result in (FrameResult(3, 0.1, "no_wire"), FrameResult(4, 0.2, "ok", max_f_N=0.0)):
        m = msg.frame_message(result, captured_unix_s=1.0, latency_ms=2.0, centerline_mm=None,
                              stress=None, over_limit=False, recording_trial=None)
        assert m["contacts"] == [] and m["max_f_lo_N"] is None and m["max_f_hi_N"] is None

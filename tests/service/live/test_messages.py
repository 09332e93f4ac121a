"""Message builders: analytic bending stress, decimation, the contact-sum sign, no NaN."""

import json
import math

import numpy as np

from lumenforce.analysis.pipeline import FrameResult
from lumenforce.devices.protocols import FTSample, RobotTelemetry
from lumenforce.service import messages as msg


def test_bending_stress_of_a_circular_arc_is_e_d_over_2r():
    # a straight wire bent to radius R: M = EI / R, stress = M (d/2) / I
    radius, ei, d = 40.0, 150.0, 0.89
    s = np.linspace(0.0, 60.0, 61)
    shape = np.column_stack([s, radius * np.sin(s / radius), radius * (1 - np.cos(s / radius))])
    material = {"ei_profile": [[0.0, ei], [500.0, ei]], "diameter_mm": d}
    out = msg.bending_stress(shape, material)
    expected = ei / radius * (d / 2) / (math.pi * d**4 / 64)
    np.testing.assert_allclose(out[:, 1], expected, rtol=1e-3)
    np.testing.assert_allclose(out[:, 0], s[1:-1])


def test_rest_curvature_turned_by_rotation_is_subtracted():
    radius, ei, d = 40.0, 150.0, 0.89
    s = np.linspace(0.0, 60.0, 61)
    shape = np.column_stack([s, radius * np.sin(s / radius), radius * (1 - np.cos(s / radius))])
    material = {"ei_profile": [[0.0, ei], [500.0, ei]], "diameter_mm": d,
                "rest_curvature": [[0.0, 1 / radius], [500.0, 1 / radius]]}
    assert np.abs(msg.bending_stress(shape, material, 0.0)[:, 1]).max() < 1e-6  # at rest
    turned = msg.bending_stress(shape, material, 180.0)[:, 1]  # curls the other way: 2 / R
    np.testing.assert_allclose(turned, 2 * ei / radius * (d / 2) / (math.pi * d**4 / 64),
                               rtol=1e-3)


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

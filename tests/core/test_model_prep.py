"""Model preparation: measurements in an image frame -> solver case -> forces back, exactly."""

import math

import numpy as np
import pytest

from lumenforce.core.fem import parse_case
from lumenforce.core.fem.frame import BaseFrame, beam_result_to_world
from lumenforce.core.fem.solve import solve_beam
from lumenforce.core.model_prep import (
    MeasuredContact,
    MeasuredWire,
    build_case,
    contact_deflections,
    contact_forces_world,
    fit_base_frame,
    shape_error,
)
from lumenforce.sim.load_scenes import NORMAL_LOAD_SPECS, normal_load_scene

SCENE = normal_load_scene(NORMAL_LOAD_SPECS[0])
PLACEMENT = BaseFrame((310.0, 140.0), 2.4)  # the wire's base as seen in the image (mm)


def _measured(scene, placement, spacing_mm=0.2):
    """The scene as an image would show it: a centerline sampled every spacing_mm."""
    arc = np.arange(0.0, scene.shape[-1, 0] + 1e-9, spacing_mm)
    local = np.column_stack([np.interp(arc, scene.shape[:, 0], scene.shape[:, 1]),
                             np.interp(arc, scene.shape[:, 0], scene.shape[:, 2])])
    world = np.array([placement.point_to_world(x, y) for x, y in local])
    contacts = []
    for s, p, n in zip(scene.s_mm, scene.contact_xy_mm, scene.normals, strict=True):
        contacts.append(MeasuredContact(float(s), np.array(placement.point_to_world(*p)),
                                        np.array(placement.vector_to_world(*n))))
    return MeasuredWire(world, arc, tuple(contacts))


def test_base_frame_is_fitted_over_the_first_millimetres():
    measured = _measured(SCENE, PLACEMENT)
    frame = fit_base_frame(measured.centerline_mm, measured.s_mm)
    assert frame.origin_mm == pytest.approx(PLACEMENT.origin_mm, abs=1e-3)
    assert frame.angle_rad == pytest.approx(PLACEMENT.angle_rad, abs=2e-4)


def test_noise_on_the_first_pixels_does_not_swing_the_base_tangent():
    measured = _measured(SCENE, PLACEMENT)
    noisy = measured.centerline_mm.copy()
    rng = np.random.default_rng(0)
    noisy[:4] += rng.normal(0, 0.05, size=(4, 2))  # a quarter pixel at 0.2 mm/px
    frame = fit_base_frame(noisy, measured.s_mm)
    assert abs(frame.angle_rad - PLACEMENT.angle_rad) < 1e-2  # a two-pixel fit: ~0.3 rad


@pytest.mark.parametrize("kind", ["wall", "pinned"])
def test_forces_come_back_in_the_image_frame_with_normal_and_tangential_parts(kind):
    measured = _measured(SCENE, PLACEMENT)
    case, frame, used = build_case(measured, SCENE.material, kind=kind)
    assert used == list(range(len(SCENE.s_mm)))
    assert case.length_mm == pytest.approx(250.0)
    forces = contact_forces_world(beam_result_to_world(solve_beam(case), frame), measured, used)
    for got, truth in zip(forces, SCENE.forces_N, strict=True):
        fx, fy = PLACEMENT.vector_to_world(*truth)
        # the base tangent comes from the centerline (as from an image), not from the truth
        tol = 1e-2 * math.hypot(fx, fy) if kind == "wall" else 5e-2 * math.hypot(fx, fy)
        assert got["fx_N"] == pytest.approx(fx, abs=tol)
        assert got["fy_N"] == pytest.approx(fy, abs=tol)
        assert got["fn_N"] == pytest.approx(got["f_N"], rel=1e-3 if kind == "wall" else 3e-2)
        assert abs(got["ft_N"]) < (1e-6 if kind == "wall" else 0.05) * got["f_N"] + 1e-12


def test_shape_error_is_zero_for_the_shape_itself_and_sees_an_offset():
    measured = _measured(SCENE, PLACEMENT)
    world = np.column_stack([measured.s_mm, measured.centerline_mm, measured.s_mm * 0])
    rmse, maxe = shape_error(measured, world)
    assert rmse < 1e-12 and maxe < 1e-12
    shifted = world.copy()
    shifted[:, 2] += 0.3
    rmse, maxe = shape_error(measured, shifted)
    assert rmse == pytest.approx(0.3) and maxe == pytest.approx(0.3)


def test_contact_deflection_against_the_rest_shape():
    straight = {"length_mm": 100.0, "ei_profile": [[0, 100.0]], "contacts": [
        {"s_mm": 50.0, "x_mm": 48.0, "y_mm": 9.0, "nx": 0.0, "ny": 1.0}],
        "prescribed": [{"s_mm": 80.0, "x_mm": 80.0, "y_mm": -3.0}]}
    assert contact_deflections(parse_case(straight)) == pytest.approx([math.hypot(2.0, 9.0),
                                                                       3.0])
    curved = {**straight, "rest_curvature": [[0, 0.01], [100, 0.01]]}  # an arc of radius 100
    a = 0.5
    arc_point = (100 * math.sin(a), 100 * (1 - math.cos(a)))
    curved["contacts"] = [{"s_mm": 50.0, "x_mm": arc_point[0], "y_mm": arc_point[1],
                           "nx": 0.0, "ny": 1.0}]
    del curved["prescribed"]
    assert contact_deflections(parse_case(curved))[0] == pytest.approx(0.0, abs=1e-4)


def test_contacts_on_the_clamp_or_beyond_the_tip_are_left_out():
    measured = _measured(SCENE, PLACEMENT)
    extra = (MeasuredContact(0.5, measured.centerline_mm[0], np.array([0.0, 1.0])),
             MeasuredContact(400.0, measured.centerline_mm[-1], np.array([0.0, 1.0])))
    with_extra = MeasuredWire(measured.centerline_mm, measured.s_mm,
                              measured.contacts + extra)
    _, _, used = build_case(with_extra, SCENE.material)
    assert used == list(range(len(SCENE.s_mm)))

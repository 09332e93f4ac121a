"""Profiles with a step (two rows at one distance from the tip): loading, evaluation on each
side, exact element integrals across the jump, the free shape of a 10 mm angled tip, and the
tables that stay refused."""

import json
import math

import numpy as np
import pytest

from lumenforce.core.fem import parse_case, solve_case
from lumenforce.core.fem.mesh import build_model
from lumenforce.core.fem.profile import ArcProfile, bending_flexibility
from lumenforce.errors import CaseError

LENGTH_MM = 100.0
K_PER_MM = 0.1  # the angled tip: 1 rad over its last 10 mm
TIP_MM = 10.0
ANGLED = [[0.0, K_PER_MM], [TIP_MM, K_PER_MM], [TIP_MM, 0.0]]
EI_STEP = [[0.0, 8.0], [TIP_MM, 8.0], [TIP_MM, 300.0], [50.0, 300.0]]  # soft tip, stiff body
STEP_S = LENGTH_MM - TIP_MM  # where the steps sit, from the base


def test_a_case_from_json_keeps_the_step_and_its_order():
    case = parse_case(json.loads(json.dumps(
        {"length_mm": LENGTH_MM, "ei_profile": EI_STEP, "rest_curvature": ANGLED})))
    assert case.ei_profile.tolist() == EI_STEP
    assert case.rest_curvature is not None and case.rest_curvature.tolist() == ANGLED
    unsorted = parse_case({"length_mm": LENGTH_MM, "ei_profile": [[50, 300.0], [0, 8.0]]})
    assert unsorted.ei_profile.tolist() == [[0.0, 8.0], [50.0, 300.0]]  # no step: any order


def test_the_profile_jumps_at_the_step():
    kappa = ArcProfile.from_tip_table(np.array(ANGLED), LENGTH_MM)
    ei = ArcProfile.from_tip_table(np.array(EI_STEP), LENGTH_MM)
    eps = 1e-9
    below, at, above = np.array([STEP_S - eps]), np.array([STEP_S]), np.array([STEP_S + eps])
    assert kappa(below)[0] == 0.0 and kappa(above)[0] == K_PER_MM  # straight body, bent tip
    assert ei(below)[0] == 300.0 and ei(above)[0] == 8.0
    assert kappa(at)[0] == K_PER_MM  # exactly at the step: the tip side
    assert kappa(np.array([0.0, LENGTH_MM])).tolist() == [0.0, K_PER_MM]
    assert kappa.integral(np.array([STEP_S, LENGTH_MM])) == pytest.approx([0.0, 1.0], abs=1e-15)


def test_an_element_across_a_step_gets_the_exact_mean_curvature():
    # tip side rises linearly toward the step, then nothing: the mean over [85, 93] mm (tip
    # distances 7..15) is the integral of 0.02 + 0.004 d over d in [7, 10], divided by 8 mm
    kappa = ArcProfile.from_tip_table(np.array([[0, 0.02], [10, 0.06], [10, 0.0]]), LENGTH_MM)
    mean = (0.02 * 3 + 0.002 * (10**2 - 7**2)) / 8.0
    s = np.array([0.0, 40.0, 85.0, 93.0, LENGTH_MM])  # no node at the step (90)
    model = build_model(LENGTH_MM, s, ArcProfile.constant(50.0, LENGTH_MM), kappa, 2e4, None)
    turn = np.diff(model.rest_angle_rad)
    assert turn[2] / model.arc0_mm[2] == pytest.approx(mean, rel=1e-12)
    assert np.diff(kappa.integral(np.array([85.0, 93.0])))[0] / 8.0 == pytest.approx(mean)
    # and its rest chord integrates the tangent of the true angle (Simpson on each side of the
    # step: ~1e-5 mm here; one Simpson rule across the kinked angle is off by 0.04 mm)
    fine = np.linspace(85.0, 93.0, 200001)
    angle = kappa.integral(fine)
    chord = [np.trapezoid(np.cos(angle), fine), np.trapezoid(np.sin(angle), fine)]
    assert model.rest_xy_mm[3] - model.rest_xy_mm[2] == pytest.approx(chord, abs=2e-5)


def test_an_element_across_an_ei_step_has_the_exact_flexibility():
    ei = ArcProfile.from_tip_table(np.array(EI_STEP), LENGTH_MM)
    h, body, tip = 10.0, 300.0, 8.0  # element [85, 95]: EI 300 on its first half, 8 after
    # integrals of (1-xi)^2, xi(1-xi), xi^2 over xi in [0, 1/2] and [1/2, 1]
    first = np.array([7 / 24, 1 / 12, 1 / 24])
    second = np.array([1 / 24, 1 / 12, 7 / 24])
    exact = h * (first / body + second / tip) * np.array([1.0, -1.0, 1.0])
    got = bending_flexibility(ei, np.array([85.0, 10.0]), np.array([95.0, 20.0]))
    assert got[0] == pytest.approx(exact, rel=1e-12)
    uniform = h / body * np.array([1 / 3, -1 / 6, 1 / 3])  # an element on one side only
    assert got[1] == pytest.approx(uniform, rel=1e-12)


@pytest.mark.parametrize("elements", [50, 47, 13])  # nodes at the step (h = 2 mm), or not
def test_free_shape_of_a_10_mm_angled_step_tip_is_a_line_then_an_arc(elements):
    result = solve_case({"length_mm": LENGTH_MM, "elements": elements, "ei_profile": EI_STEP,
                         "rest_curvature": ANGLED})
    shape = np.array(result["shape"])
    h = LENGTH_MM / elements
    # Simpson's rule per piece of the arc: error ~ arc (k h)^4 / 2880
    tol = TIP_MM * (K_PER_MM * h) ** 4 / 1000.0
    phi = K_PER_MM * TIP_MM
    end = [STEP_S + math.sin(phi) / K_PER_MM, (1.0 - math.cos(phi)) / K_PER_MM]
    assert shape[-1, 1:3] == pytest.approx(end, abs=tol)
    assert shape[-1, 3] == pytest.approx(phi, abs=1e-12)
    straight = shape[:, 0] <= STEP_S + 1e-9
    assert np.abs(shape[straight, 2]).max() < 1e-12  # straight up to the step
    assert np.abs(shape[straight, 3]).max() < 1e-12


@pytest.mark.parametrize(("table", "field", "needle"), [
    ([[0, 0.1], [10, 0.1], [10, 0.0], [10, 0.05]], "rest_curvature[3][0]",
     "a third row at distance 10.0 mm (also rest_curvature[1] and rest_curvature[2])"),
    ([[10, 0.0], [0, 0.1], [10, 0.1]], "rest_curvature[1][0]", "non-decreasing"),
    ([[0, 0.1], [0, 0.0], [10, 0.0]], "rest_curvature[1][0]",
     "duplicate distance 0 mm (also rest_curvature[0])"),
])
def test_tables_a_step_does_not_explain_are_refused(table, field, needle):
    with pytest.raises(CaseError) as info:
        parse_case({"length_mm": LENGTH_MM, "ei_profile": EI_STEP, "rest_curvature": table})
    assert info.value.field == field
    assert needle in str(info.value)

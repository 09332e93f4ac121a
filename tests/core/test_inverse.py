"""The frame inverse's contact rules against forward solutions of the independent continuum
solver: a tip pressed end-on into a wall is held at the wire's end (and pinned where the
wall's friction holds it), and a wall never pulls (a contact that would is released)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lumenforce.core.continuum import solve_continuum
from lumenforce.core.inverse import fit_contacts, solve_frame
from lumenforce.core.model_prep import MeasuredContact, MeasuredWire

LENGTH_MM = 60.0
MATERIAL = {"ei_profile": [[0.0, 40.0], [20.0, 300.0]], "ea_N": 2.0e4, "kga_N": 8.0e3,
            "elements": 120}
ANGLE_RAD = math.radians(20.0)  # the wire's axis this far from the wall normal: end-on


def _forward(loads: list[dict[str, float]]) -> np.ndarray:
    """The continuum shape [s, x, y, theta] of the cantilever under dead point loads."""
    case = {"length_mm": LENGTH_MM, **{k: MATERIAL[k] for k in ("ei_profile", "ea_N", "kga_N")},
            "loads": loads}
    return np.asarray(solve_continuum(case)["shape"])


SIDE_S_MM, SIDE_N = 48.0, 0.03  # the second contact ~10 mm behind the tip


def _end_on(tangential_ratio: float, side: bool = False
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A wire pushed into a wall whose normal makes ANGLE_RAD with the (unloaded) axis: the
    wall's force on the tip f = fn n + ft t (and, with `side`, a frictionless wall contact
    SIDE_S_MM along the wire, its force kept normal to the deformed wire by iterating the
    dead load's direction); the shape, the tip wall's normal, the tip force and the side
    contact's force."""
    normal = np.array([-math.cos(ANGLE_RAD), math.sin(ANGLE_RAD)])
    tangent = np.array([-normal[1], normal[0]])
    fn = 0.06
    force = fn * normal + tangential_ratio * fn * tangent
    tip = {"s_mm": LENGTH_MM, "fx_N": float(force[0]), "fy_N": float(force[1])}
    side_force = np.array([0.0, -SIDE_N])
    shape = _forward([tip])
    for _ in range(8 if side else 0):
        theta = float(np.interp(SIDE_S_MM, shape[:, 0], shape[:, 3]))
        side_force = SIDE_N * np.array([math.sin(theta), -math.cos(theta)])
        shape = _forward([tip, {"s_mm": SIDE_S_MM, "fx_N": float(side_force[0]),
                                "fy_N": float(side_force[1])}])
    return shape, normal, force, side_force


def _measured(shape: np.ndarray, contacts: list[MeasuredContact]) -> MeasuredWire:
    grid = np.linspace(0.0, LENGTH_MM, 601)
    xy = np.column_stack([np.interp(grid, shape[:, 0], shape[:, c]) for c in (1, 2)])
    s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    return MeasuredWire(xy, s, tuple(contacts))


def _tip_contact(shape: np.ndarray, normal: np.ndarray) -> MeasuredContact:
    return MeasuredContact(LENGTH_MM, shape[-1, 1:3].copy(), normal, at_tip=True)


def test_an_end_on_tip_is_held_at_the_end_and_its_force_recovered():
    shape, normal, force, _ = _end_on(0.0)
    # the wire is bent, but its end meets the wall nearly head-on
    tip_tangent = np.array([math.cos(shape[-1, 3]), math.sin(shape[-1, 3])])
    assert math.degrees(math.acos(-tip_tangent @ normal)) < 35.0
    fit = fit_contacts(_measured(shape, [_tip_contact(shape, normal)]), MATERIAL)
    assert fit.pinned == frozenset() and fit.dropped == 0
    (got,) = fit.forces
    assert got["fn_N"] == pytest.approx(force @ normal, rel=0.005)
    assert abs(got["ft_N"]) < 1e-9  # a frictionless wall contact: along the normal only
    assert math.dist(fit.world_shape[-1, 1:3], shape[-1, 1:3]) < 0.05


def test_an_end_on_tip_held_by_friction_is_pinned_with_its_tangential_force():
    shape, normal, force, side_force = _end_on(0.6, side=True)  # friction holds the tip
    at = np.array([np.interp(SIDE_S_MM, shape[:, 0], shape[:, c]) for c in (1, 2)])
    side = MeasuredContact(SIDE_S_MM, at, side_force / np.hypot(*side_force))
    measured = _measured(shape, [side, _tip_contact(shape, normal)])
    fit = fit_contacts(measured, MATERIAL)
    assert fit.pinned == frozenset({1})
    by_index = dict(zip(fit.used, fit.forces, strict=True))
    tangent = np.array([-normal[1], normal[0]])
    # a force 20 degrees off the wire's axis is mostly axial and barely bends the wire: the
    # shape fits within 2 um of the truth, fn within 10 % (without the pin: no tip force)
    assert fit.maxe_mm < 0.01
    assert by_index[1]["fn_N"] == pytest.approx(force @ normal, rel=0.10)
    assert by_index[1]["ft_N"] == pytest.approx(force @ tangent, rel=0.05)
    assert by_index[0]["fn_N"] == pytest.approx(SIDE_N, rel=0.03)


def test_a_frictionless_end_on_tip_with_a_second_contact_stays_held():
    shape, normal, force, side_force = _end_on(0.0, side=True)
    at = np.array([np.interp(SIDE_S_MM, shape[:, 0], shape[:, c]) for c in (1, 2)])
    side = MeasuredContact(SIDE_S_MM, at, side_force / np.hypot(*side_force))
    fit = fit_contacts(_measured(shape, [side, _tip_contact(shape, normal)]), MATERIAL)
    assert fit.pinned == frozenset()
    by_index = dict(zip(fit.used, fit.forces, strict=True))
    assert by_index[1]["fn_N"] == pytest.approx(force @ normal, rel=0.01)
    assert by_index[0]["fn_N"] == pytest.approx(SIDE_N, rel=0.01)


def test_a_contact_the_wall_would_have_to_pull_is_released_and_the_rest_resolved():
    load = {"s_mm": 40.0, "fx_N": 0.0, "fy_N": 0.02}
    shape = _forward([load])
    at = lambda s: np.array([np.interp(s, shape[:, 0], shape[:, c]) for c in (1, 2)])  # noqa: E731
    pushing = MeasuredContact(40.0, at(40.0), np.array([0.0, 1.0]))
    # a "contact" on the free end whose wall would have to hold the wire up: it pulls
    phantom = MeasuredContact(55.0, at(55.0) + np.array([0.0, -0.05]), np.array([0.0, 1.0]))
    fit = solve_frame(_measured(shape, [pushing, phantom]), MATERIAL)
    assert fit.dropped == 1 and fit.used == [0]
    assert all(f["fn_N"] >= 0.0 for f in fit.forces)
    assert fit.forces[0]["fn_N"] == pytest.approx(0.02, rel=0.02)

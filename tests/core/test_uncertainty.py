"""The 90 % force intervals against analytic results: the centerline's scatter recovered from
noisy points, the base fit's tangent error against a Monte Carlo of the fit, and the
interval of a small-deflection cantilever contact against its beam-theory stiffness, its EI
part against the force's exact scaling with EI."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from lumenforce.core.inverse import solve_frame
from lumenforce.core.model_prep import (
    MeasuredContact,
    MeasuredWire,
    base_angle_sigma_rad,
    fit_base_frame,
)
from lumenforce.core.uncertainty import (
    Z90,
    FrameErrors,
    centerline_scatter_mm,
    force_intervals,
)

LENGTH_MM, EI = 60.0, 200.0
MATERIAL = {"ei_profile": [[0.0, EI], [60.0, EI]], "ea_N": 2.0e5, "kga_N": 8.0e4,
            "elements": 120}
A_MM = 40.0  # where the wall pushes the wire


def _cantilever(force_N: float) -> MeasuredWire:
    """A straight cantilever along x pushed at A_MM by -y force_N (small deflection): the
    Euler-Bernoulli shape, sampled every 0.1 mm, with the contact at A_MM."""
    s = np.linspace(0.0, LENGTH_MM, 601)
    a = A_MM
    y = np.where(s <= a, s**2 * (3 * a - s), a**2 * (3 * s - a)) * (-force_N / (6 * EI))
    xy = np.column_stack([s, y])
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    k = int(np.argmin(abs(s - a)))
    contact = MeasuredContact(float(arc[k]), xy[k].copy(), np.array([0.0, -1.0]), False)
    return MeasuredWire(xy, arc, (contact,))


def test_the_scatter_of_noisy_points_about_a_smooth_curve_is_recovered():
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 1.0, 400)
    curve = np.column_stack([60 * t, 8 * np.sin(2.5 * t) + 3 * t**3])  # bends, not noise
    assert centerline_scatter_mm(curve) < 2e-3
    for sigma in (0.02, 0.1):
        normal = rng.normal(0.0, sigma, len(t))
        tangent = np.gradient(curve, axis=0)
        tangent /= np.hypot(*tangent.T)[:, None]
        noisy = curve + normal[:, None] * np.column_stack([-tangent[:, 1], tangent[:, 0]])
        assert centerline_scatter_mm(noisy) == pytest.approx(sigma, rel=0.12)


def test_the_base_tangent_error_matches_a_monte_carlo_of_the_fit():
    s = np.linspace(0.0, 30.0, 151)
    curve = np.column_stack([s, 0.002 * s**2])
    sigma = 0.05
    predicted = base_angle_sigma_rad(curve, s, sigma)
    rng = np.random.default_rng(3)
    truth = fit_base_frame(curve, s).angle_rad
    across = [np.column_stack([np.zeros_like(s), rng.normal(0, sigma, len(s))])
              for _ in range(400)]
    angles = [fit_base_frame(curve + noise, s).angle_rad - truth for noise in across]
    assert np.std(angles) == pytest.approx(predicted, rel=0.15)


def _fit(force_N: float):
    measured = _cantilever(force_N)
    return measured, solve_frame(measured, MATERIAL)


def test_a_cantilever_contact_interval_follows_its_beam_theory_stiffness():
    measured, fit = _fit(0.01)
    (got,) = fit.forces
    assert got["f_N"] == pytest.approx(0.01, rel=0.005)
    sigma = 0.02
    errors = FrameErrors(sigma, (0.0,), 0.0, 0.0)
    (lo, hi), = force_intervals(fit, measured, errors)
    stiffness = 3 * EI / A_MM**3  # N/mm of a cantilever at its load point
    assert (hi - lo) / 2 == pytest.approx(Z90 * stiffness * sigma, rel=0.03)
    assert lo < got["f_N"] < hi
    # twice the position error, twice the interval: the noise level is what it scales with
    (lo2, hi2), = force_intervals(fit, measured, replace(errors, position_mm=2 * sigma))
    assert (hi2 - lo2) == pytest.approx(2 * (hi - lo), rel=0.03)


def test_the_ei_tolerance_is_the_force_s_relative_range():
    measured, fit = _fit(0.01)
    f = fit.forces[0]["f_N"]
    exact = FrameErrors(0.0, (0.0,), 0.0, 0.0)
    (lo, hi), = force_intervals(fit, measured, exact)
    assert hi - lo < 1e-6 * f  # no error source: no width (but the solver tolerance)
    (lo, hi), = force_intervals(fit, measured, replace(exact, ei_tolerance=0.15))
    assert (lo, hi) == pytest.approx((0.85 * f, 1.15 * f), rel=1e-9)
    # independently: the same measured shape with a 15 % stiffer wire needs 15 % more force
    stiffer = {**MATERIAL, "ei_profile": [[0.0, 1.15 * EI], [60.0, 1.15 * EI]]}
    assert solve_frame(measured, stiffer).forces[0]["f_N"] == pytest.approx(1.15 * f, rel=2e-3)


def test_a_turned_normal_and_a_turned_base_widen_the_interval():
    measured, fit = _fit(0.01)
    base = FrameErrors(0.0, (0.0,), 0.0, 0.0)
    (lo_n, hi_n), = force_intervals(fit, measured, replace(base, normal_rad=(0.2,)))
    (lo_b, hi_b), = force_intervals(fit, measured, replace(base, base_angle_rad=0.01))
    f = fit.forces[0]["f_N"]
    # a frictionless wall turned by 0.2 rad needs about 1 / cos(0.2) of the force to hold the
    # same closure: a 2 % sigma, 90 % half-width ~3.3 %
    assert (hi_n - lo_n) / 2 == pytest.approx(Z90 * (1 / math.cos(0.2) - 1) * f, rel=0.5)
    # turning the base by 0.01 rad moves the contact across the wire by ~A * 0.01 mm: the
    # same interval as that position error
    (lo_p, hi_p), = force_intervals(fit, measured, replace(base, position_mm=A_MM * 0.01))
    assert hi_b - lo_b == pytest.approx(hi_p - lo_p, rel=0.05)


def test_the_one_step_response_matches_full_solves_of_the_moved_walls():
    from lumenforce.core.fem.solve import resolve_near, solve_beam

    measured, fit = _fit(0.01)
    case = fit.case
    moved = case.contacts.copy()
    moved[0, 1:3] += 0.05 * moved[0, 3:5]
    turned = case.contacts.copy()
    c, s = math.cos(0.05), math.sin(0.05)
    nx, ny = turned[0, 3:5]
    turned[0, 3:5] = (c * nx - s * ny, s * nx + c * ny)
    variants = [replace(case, contacts=moved), replace(case, contacts=turned)]
    f0 = float(np.hypot(*fit.solved.contact_f_N[0]))
    for got, variant in zip(resolve_near(case, fit.solved, variants), variants, strict=True):
        full = solve_beam(replace(variant, initial=fit.solved.warm_start()))
        change_full = float(np.hypot(*full.contact_f_N[0])) - f0
        change_linear = float(np.hypot(*got[0])) - f0
        assert abs(change_full) > 1e-5
        assert change_linear == pytest.approx(change_full, rel=0.05)


def test_the_model_error_adds_its_relative_sigma():
    measured, fit = _fit(0.01)
    f = fit.forces[0]["f_N"]
    (lo, hi), = force_intervals(fit, measured, FrameErrors(0.0, (0.0,), 0.0, 0.0, (0.1,)))
    assert (lo, hi) == pytest.approx((f * (1 - Z90 * 0.1), f * (1 + Z90 * 0.1)), rel=1e-6)

"""The compiled kernels against the numpy reference they replace: element forces and tangents
assembled, contact terms (sliding, held, crossing elements, at the clamped base and the tip),
and whole solves of realistic cases with either."""

import numpy as np
import pytest

from lumenforce.core.fem.assembly import BandedAssembler
from lumenforce.core.fem.case import parse_case
from lumenforce.core.fem.contact import ContactSet, WallContact, contact_terms
from lumenforce.core.fem.element import element_state, element_tangent
from lumenforce.core.fem.kernels import band_cholesky_solve, beam_system, contact_system
from lumenforce.core.fem.mesh import build_model, node_positions
from lumenforce.core.fem.newton import NewtonSettings
from lumenforce.core.fem.profile import ArcProfile
from lumenforce.core.fem.solve import result_dict, solve_parsed

from .cases import guidewire_contact_case, realistic_load_cases


def _model(n_el=40, length=120.0, curvature=0.01, kga=None):
    s = node_positions(length, n_el, [])
    ei = ArcProfile.from_tip_table(np.array([[0.0, 40.0], [30.0, 400.0], [120.0, 400.0]]),
                                   length)
    return build_model(length, s, ei, ArcProfile.constant(curvature, length), 2.0e4, kga)


def _bent(model, seed, size=0.05):
    rng = np.random.default_rng(seed)
    angle = model.rest_angle_rad + np.cumsum(rng.normal(0, size, model.n_nodes))
    steps = np.diff(model.s_mm)[:, None] * np.column_stack([np.cos(angle[:-1]),
                                                           np.sin(angle[:-1])])
    xy = np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)]) * (1 + rng.normal(0, 1e-4))
    return xy, angle + rng.normal(0, 0.01, model.n_nodes)


@pytest.mark.parametrize("kga", [None, 500.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_element_kernel_matches_the_numpy_elements(kga, seed):
    model = _model(kga=kga)
    xy, psi = _bent(model, seed)
    el = element_state(model, xy, psi)
    asm = BandedAssembler(model.n_nodes, np.array([0, 1, 2]))
    n, e = asm.n_dofs, model.n_elements
    residual, band = np.empty(n), np.empty((6, n))
    force, moments, axial, chord, energy = (np.empty((e, 6)), np.empty((e, 2)), np.empty(e),
                                            np.empty(e), np.empty(e))
    beam_system(xy, psi, model.theta0_rad, model.arc_rest_mm, model.ea_N,
                model.bending_stiffness, residual, band, force, axial, moments, chord, energy)
    scale = np.abs(el.force).max()
    np.testing.assert_allclose(force, el.force, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(residual, asm.vector(el.force), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(axial, el.axial_N, rtol=1e-11, atol=1e-12 * scale)
    np.testing.assert_allclose(moments, el.moment_Nmm, rtol=1e-11, atol=1e-12 * scale)
    np.testing.assert_allclose(chord, el.chord_mm, rtol=1e-14)
    np.testing.assert_allclose(energy, el.energy_Nmm, rtol=1e-9, atol=1e-14)
    expected = asm.band(element_tangent(model, el))
    np.testing.assert_allclose(band, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_the_contact_kernel_matches_the_numpy_contact_terms():
    model = _model()
    xy, psi = _bent(model, 3)
    rng = np.random.default_rng(4)
    contacts = []
    for s in (0.5, 2.0, 31.0, 47.3, 88.0, 119.0, 120.0):  # base, crossing, tip
        j = int(np.searchsorted(model.s_mm, s))
        j = min(j, model.n_nodes - 1)
        normal = np.array([-np.sin(psi[j]), np.cos(psi[j])])
        point = xy[j] + rng.normal(0, 0.3, 2)
        guess = s + rng.normal(0, 4.0)  # a few elements off: the point slides across them
        contacts.append(WallContact(point, normal, float(np.clip(guess, 0, 120)),
                                    held=s == 120.0))
    cset = ContactSet.of(tuple(contacts))
    for slide in (True, False):
        ref = contact_terms(model, xy, psi, cset, cset.s_guess_mm, slide)
        k = len(cset)
        out = [np.empty(k), np.empty(k, np.int64), np.empty((k, 6)), np.empty((k, 2)),
               np.empty(k), np.empty((k, 2)), np.empty((k, 6)), np.empty((k, 6)), np.empty(k)]
        sliding = ~cset.held if slide else np.zeros(k, bool)
        contact_system(model.s_mm, model.arc0_mm, xy, psi, cset.normals, cset.points_mm,
                       cset.s_guess_mm, sliding, 8, *out)
        gap, element, gradient, hessian, s_mm, points, slides, shift, slope = out
        np.testing.assert_array_equal(3 * element[:, None] + np.arange(6), ref.dofs)
        for got, want in ((gap, ref.gap_mm), (gradient, ref.gradient),
                          (hessian, ref.hessian_rot), (s_mm, ref.s_mm), (points, ref.xy_mm),
                          (slides, ref.slide), (shift, ref.force_shift),
                          (slope, ref.normal_slope)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_the_band_cholesky_solves_like_dense_algebra_and_refuses_an_indefinite_matrix():
    rng = np.random.default_rng(7)
    n, p = 40, 5
    dense = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - p), i + 1):
            dense[i, j] = dense[j, i] = rng.normal()
    dense += 12.0 * np.eye(n)
    band = np.zeros((p + 1, n))
    for k in range(p + 1):
        band[k, : n - k] = np.diagonal(dense, -k)
    rhs = np.asfortranarray(rng.normal(size=(n, 3)))
    x = rhs.copy(order="F")
    assert band_cholesky_solve(band.copy(), x) == 0
    np.testing.assert_allclose(x, np.linalg.solve(dense, rhs), atol=1e-12)
    band[0, 17] = -5.0  # no longer positive definite
    y = rhs.copy(order="F")
    assert band_cholesky_solve(band, y) > 0
    np.testing.assert_array_equal(y, rhs)  # untouched: the caller falls back to LU


def _solve(case, kernels):
    parsed = parse_case(case)
    model, sol = solve_parsed(parsed, settings=NewtonSettings(kernels=kernels))
    return result_dict(parsed, model, sol, 0.0)


@pytest.mark.parametrize("which", ["contacts", "loads0", "loads1", "loads2"])
def test_solves_with_the_compiled_kernels_equal_the_numpy_reference(which):
    if which == "contacts":
        case = guidewire_contact_case()
    else:
        material = guidewire_contact_case()
        case = {k: v for k, v in material.items() if k != "contacts"}
        case["loads"] = realistic_load_cases()[int(which[-1])]
    compiled, reference = _solve(case, "compiled"), _solve(case, "numpy")
    assert compiled["iterations"] == reference["iterations"]
    np.testing.assert_allclose(np.array(compiled["shape"]), np.array(reference["shape"]),
                               atol=1e-9)
    for key in ("contact_forces", "reactions"):
        for got, want in zip(compiled[key], reference[key], strict=True):
            assert got["fx_N"] == pytest.approx(want["fx_N"], rel=1e-7, abs=1e-10)
            assert got["fy_N"] == pytest.approx(want["fy_N"], rel=1e-7, abs=1e-10)
    assert compiled["max_stress_MPa"] == pytest.approx(reference["max_stress_MPa"], rel=1e-8)


def test_warm_up_compiles_every_kernel():
    from lumenforce.core.fem import kernels

    kernels.warm_up()
    for kernel in (kernels.beam_system, kernels.contact_system, kernels.band_cholesky_solve):
        assert kernel.signatures, kernel  # compiled (or loaded from the cache) for real arrays

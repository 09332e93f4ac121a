"""The corotational element: tangent = derivative of forces = Hessian of energy, objectivity."""

import numpy as np
import pytest

from lumenforce.core.fem.element import element_state, element_tangent
from lumenforce.core.fem.mesh import build_model, node_positions
from lumenforce.core.fem.profile import ArcProfile


def _model(kga, curvature=0.0, n_el=5, length=12.0):
    s = node_positions(length, n_el, [])
    return build_model(length, s, ArcProfile.constant(3.0, length),
                       ArcProfile.constant(curvature, length), 800.0, kga)


def _perturbed(model, seed, size=0.2):
    rng = np.random.default_rng(seed)
    xy = model.rest_xy_mm + rng.normal(0, size, model.rest_xy_mm.shape)
    psi = model.rest_angle_rad + rng.normal(0, size, model.n_nodes)
    return xy, psi


def _forces(model, dofs):
    d = dofs.reshape(-1, 3)
    return element_state(model, d[:, :2], d[:, 2])


@pytest.mark.parametrize("kga", [None, 50.0])
@pytest.mark.parametrize("curvature", [0.0, 0.08])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tangent_matches_finite_differences_of_forces(kga, curvature, seed):
    model = _model(kga, curvature)
    xy, psi = _perturbed(model, seed)
    dofs = np.column_stack([xy, psi]).ravel()
    state = _forces(model, dofs)
    tangent = element_tangent(model, state)
    h = 1e-6
    for e in range(model.n_elements):
        numeric = np.zeros((6, 6))
        for j in range(6):
            step = np.zeros_like(dofs)
            step[3 * e + j] = h
            numeric[:, j] = (_forces(model, dofs + step).force[e]
                             - _forces(model, dofs - step).force[e]) / (2 * h)
        scale = np.abs(tangent[e]).max()
        assert np.abs(numeric - tangent[e]).max() < 1e-6 * scale
        assert np.allclose(tangent[e], tangent[e].T, atol=1e-9 * scale)


@pytest.mark.parametrize("kga", [None, 50.0])
def test_forces_are_the_gradient_of_the_strain_energy(kga):
    model = _model(kga, 0.05)
    xy, psi = _perturbed(model, 7)
    dofs = np.column_stack([xy, psi]).ravel()
    force = _forces(model, dofs).force
    h = 1e-6
    for e in range(model.n_elements):
        for j in range(6):
            step = np.zeros_like(dofs)
            step[3 * e + j] = h
            up = _forces(model, dofs + step).energy_Nmm[e]
            down = _forces(model, dofs - step).energy_Nmm[e]
            assert (up - down) / (2 * h) == pytest.approx(force[e, j], abs=1e-6 * np.abs(
                force[e]).max())


@pytest.mark.parametrize("angle", [0.3, -2.0, np.pi, 5.0])
def test_rigid_motion_of_the_rest_shape_is_stress_free(angle):
    model = _model(50.0, 0.1)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    xy = model.rest_xy_mm @ rot.T + np.array([3.0, -7.0])
    state = element_state(model, xy, model.rest_angle_rad + angle)
    assert np.abs(state.force).max() < 1e-9
    assert np.abs(state.energy_Nmm).max() < 1e-18


def test_rigid_modes_are_in_the_tangent_null_space():
    model = _model(None, 0.0, n_el=1)
    state = element_state(model, model.rest_xy_mm, model.rest_angle_rad)
    k = element_tangent(model, state)[0]
    (x1, y1), (x2, y2) = model.rest_xy_mm
    modes = np.array([[1, 0, 0, 1, 0, 0], [0, 1, 0, 0, 1, 0], [-y1, x1, 1, -y2, x2, 1]], float)
    assert np.abs(k @ modes.T).max() < 1e-9 * np.abs(k).max()
    assert np.linalg.matrix_rank(k, tol=1e-9 * np.abs(k).max()) == 3


def test_forces_rotate_with_a_rotated_deformed_state():
    """Objectivity: internal forces of a rotated state are the rotated forces."""
    model = _model(50.0, 0.05)
    xy, psi = _perturbed(model, 3)
    angle = 1.1
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    base = element_state(model, xy, psi)
    turned = element_state(model, xy @ rot.T, psi + angle)
    for a in (0, 3):
        assert np.allclose(turned.force[:, a:a + 2], base.force[:, a:a + 2] @ rot.T, atol=1e-10)
    assert np.allclose(turned.force[:, [2, 5]], base.force[:, [2, 5]], atol=1e-10)
    assert np.allclose(turned.energy_Nmm, base.energy_Nmm)


def test_linear_timoshenko_stiffness_of_a_single_element():
    """Small tip load on one element: delta = P L^3 / 3EI + P L / kGA (exact for the element)."""
    length, ei, kga = 10.0, 3.0, 50.0
    s = node_positions(length, 1, [])
    model = build_model(length, s, ArcProfile.constant(ei, length),
                        ArcProfile.constant(0.0, length), 1e6, kga)
    state = element_state(model, model.rest_xy_mm, model.rest_angle_rad)
    k = element_tangent(model, state)[0][3:, 3:]
    deflection = np.linalg.solve(k, [0.0, 1e-3, 0.0])[1]
    assert deflection == pytest.approx(1e-3 * (length**3 / (3 * ei) + length / kga), rel=1e-9)

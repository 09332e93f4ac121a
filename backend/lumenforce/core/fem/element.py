"""Corotational planar Timoshenko beam element, vectorised over all elements.

Each element's deformation is measured in a frame that follows its chord, so arbitrarily large
rotations cost nothing in accuracy; in that frame the element is a linear Timoshenko beam
(exact end stiffness for a uniform shear-flexible beam) whose axial strain includes the arc
length added by bending (the shallow-arch "bowing" term). Without that term the chord of a
bent element is shorter than its arc, which a nearly inextensible wire turns into spurious
axial force: the inverse problem is very sensitive to it.

State: node positions X (n, 2) in mm and absolute cross-section angles psi (n,) in rad.
Element DOF order: [x1, y1, psi1, x2, y2, psi2].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh import BeamModel, bowing

# the Hessian of q = bowing(t1, t2) (arc added by a cubic's bowing)
_Q_HESS = np.array([[4.0, -1.0], [-1.0, 4.0]]) / 30.0


@dataclass(frozen=True)
class ElementState:
    """Per-element results: global forces (e, 6), local forces and strains, and the
    intermediates that `element_tangent` needs (so a converged state costs no tangent)."""

    force: np.ndarray
    axial_N: np.ndarray
    moment_Nmm: np.ndarray  # (e, 2): bending moment at the start and end node (m = EI kappa sign)
    chord_mm: np.ndarray
    energy_Nmm: np.ndarray
    _cos: np.ndarray
    _sin: np.ndarray
    _local: tuple[np.ndarray, ...]  # one_q, q1, q2, k11, k12, k22, p_l, p_t, arc_rest


def element_state(model: BeamModel, xy: np.ndarray, psi: np.ndarray) -> ElementState:
    """Internal nodal forces of every element for the current state."""
    d = xy[1:] - xy[:-1]
    chord = np.hypot(d[:, 0], d[:, 1])
    c, s = d[:, 0] / chord, d[:, 1] / chord
    theta0 = model.theta0_rad
    psi1, psi2 = psi[:-1], psi[1:]
    predicted = 0.5 * ((psi1 - theta0[:, 0]) + (psi2 - theta0[:, 1]))
    ca, sa = np.cos(predicted), np.sin(predicted)
    beta = predicted + np.arctan2(ca * s - sa * c, ca * c + sa * s)
    t1, t2 = psi1 - beta, psi2 - beta

    q = bowing(t1, t2)
    arc_rest = model.arc_rest_mm
    strain = chord * (1.0 + q) / arc_rest - 1.0
    axial = model.ea_N * strain
    q1 = (4 * t1 - t2) / 30.0
    q2 = (4 * t2 - t1) / 30.0

    kb = model.bending_stiffness
    k11, k_off, k22 = kb[:, 0], kb[:, 1], kb[:, 2]
    dt1, dt2 = t1 - theta0[:, 0], t2 - theta0[:, 1]
    m1 = k11 * dt1 + k_off * dt2
    m2 = k_off * dt1 + k22 * dt2

    one_q = 1.0 + q
    p_l = axial * one_q
    p_1 = m1 + axial * chord * q1
    p_2 = m2 + axial * chord * q2
    p_t = (p_1 + p_2) / chord  # transverse end force pair that balances the end moments

    n_el = len(chord)
    force = np.empty((n_el, 6))
    force[:, 0] = -c * p_l - s * p_t
    force[:, 1] = -s * p_l + c * p_t
    force[:, 2] = p_1
    force[:, 3] = -force[:, 0]
    force[:, 4] = -force[:, 1]
    force[:, 5] = p_2

    energy = 0.5 * model.ea_N * arc_rest * strain**2 + 0.5 * (dt1 * m1 + dt2 * m2)
    moments = np.empty((len(chord), 2))
    moments[:, 0] = -m1
    moments[:, 1] = m2
    local = (one_q, q1, q2, k11, k_off, k22, p_l, p_t, arc_rest)
    return ElementState(force, axial, moments, chord, energy, c, s, local)


def element_tangent(model: BeamModel, st: ElementState) -> np.ndarray:
    """Consistent tangent stiffness (e, 6, 6) of every element at the state `st`."""
    c, s, chord, axial = st._cos, st._sin, st.chord_mm, st.axial_N
    one_q, q1, q2, k11, k_off, k22, p_l, p_t, arc_rest = st._local
    n_el = len(chord)
    stiff_axial = model.ea_N / arc_rest
    dmat = np.zeros((n_el, 4, 4))
    dmat[:, 0, 0] = stiff_axial * one_q**2
    dmat[:, 0, 1] = dmat[:, 1, 0] = stiff_axial * one_q * chord * q1 + axial * q1
    dmat[:, 0, 2] = dmat[:, 2, 0] = stiff_axial * one_q * chord * q2 + axial * q2
    nl = axial * chord
    sc2 = stiff_axial * chord**2
    dmat[:, 1, 1] = k11 + sc2 * q1 * q1 + nl * _Q_HESS[0, 0]
    dmat[:, 2, 2] = k22 + sc2 * q2 * q2 + nl * _Q_HESS[1, 1]
    dmat[:, 1, 2] = dmat[:, 2, 1] = k_off + sc2 * q1 * q2 + nl * _Q_HESS[0, 1]

    # B = d(l, theta1, theta2)/d(dofs): rows r, e3 - z/l, e6 - z/l with r the chord direction
    # [-c, -s, 0, c, s, 0] and z its normal [s, -c, 0, -s, c, 0]. A fourth row z carries the
    # geometric stiffness p_l/l z z^T + p_t/l (r z^T + z r^T) through the same product.
    zc, zs = s / chord, -c / chord
    bmat = np.zeros((n_el, 4, 6))
    bmat[:, 0, 0], bmat[:, 0, 1], bmat[:, 0, 3], bmat[:, 0, 4] = -c, -s, c, s
    bmat[:, 1, 0] = bmat[:, 2, 0] = -zc
    bmat[:, 1, 1] = bmat[:, 2, 1] = -zs
    bmat[:, 1, 3] = bmat[:, 2, 3] = zc
    bmat[:, 1, 4] = bmat[:, 2, 4] = zs
    bmat[:, 1, 2] = 1.0
    bmat[:, 2, 5] = 1.0
    bmat[:, 3, 0], bmat[:, 3, 1], bmat[:, 3, 3], bmat[:, 3, 4] = s, -c, -s, c
    dmat[:, 3, 3] = p_l / chord
    dmat[:, 0, 3] = dmat[:, 3, 0] = p_t / chord
    k = np.matmul(np.matmul(bmat.transpose(0, 2, 1), dmat), bmat)
    return k

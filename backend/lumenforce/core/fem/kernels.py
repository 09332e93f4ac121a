"""Compiled kernels of the Newton iteration (numba, nogil, cached on disk): the corotational
elements' internal forces and tangent assembled straight into the banded system, the contact
terms, and the banded Cholesky solve.

A warm solve is a few Newton iterations of ~100 elements: in numpy it is ~1200 small array
calls whose cost is per call, not per element. Here each is one call over plain loops. The
numpy implementation (element.py, assembly.py, contact.py) stays the reference: the tests
compare the two, and `NewtonSettings(kernels="numpy")` solves with it.

Formulas are those of element.py and contact.py, written out per element and per contact.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def beam_system(xy, psi, theta0, arc_rest, ea, kb, residual, band, force, axial, moments,
                chord, energy):  # pragma: no cover - compiled (tested through the solver)
    """Internal nodal forces of every element summed into residual (3n,), their consistent
    tangents' lower triangles summed into band (6, 3n) (LAPACK pb layout), and per element
    force (e, 6), axial (e,), moments (e, 2), chord (e,), energy (e,): element_state and
    element_tangent of element.py, assembled."""
    residual[:] = 0.0
    band[:, :] = 0.0
    dmat = np.zeros((4, 4))
    bmat = np.zeros((4, 6))
    db = np.zeros((4, 6))
    f = np.zeros(6)
    for e in range(xy.shape[0] - 1):
        dx = xy[e + 1, 0] - xy[e, 0]
        dy = xy[e + 1, 1] - xy[e, 1]
        length = math.sqrt(dx * dx + dy * dy)
        c, s = dx / length, dy / length
        psi1, psi2 = psi[e], psi[e + 1]
        predicted = 0.5 * ((psi1 - theta0[e, 0]) + (psi2 - theta0[e, 1]))
        ca, sa = math.cos(predicted), math.sin(predicted)
        beta = predicted + math.atan2(ca * s - sa * c, ca * c + sa * s)
        t1, t2 = psi1 - beta, psi2 - beta
        q = (2.0 * t1 * t1 - t1 * t2 + 2.0 * t2 * t2) / 30.0
        rest = arc_rest[e]
        strain = length * (1.0 + q) / rest - 1.0
        n_axial = ea[e] * strain
        q1 = (4.0 * t1 - t2) / 30.0
        q2 = (4.0 * t2 - t1) / 30.0
        k11, k12, k22 = kb[e, 0], kb[e, 1], kb[e, 2]
        dt1, dt2 = t1 - theta0[e, 0], t2 - theta0[e, 1]
        m1 = k11 * dt1 + k12 * dt2
        m2 = k12 * dt1 + k22 * dt2
        one_q = 1.0 + q
        p_l = n_axial * one_q
        p_1 = m1 + n_axial * length * q1
        p_2 = m2 + n_axial * length * q2
        p_t = (p_1 + p_2) / length
        f[0] = -c * p_l - s * p_t
        f[1] = -s * p_l + c * p_t
        f[2] = p_1
        f[3] = -f[0]
        f[4] = -f[1]
        f[5] = p_2
        base = 3 * e
        for a in range(6):
            residual[base + a] += f[a]
            force[e, a] = f[a]
        axial[e] = n_axial
        moments[e, 0] = -m1
        moments[e, 1] = m2
        chord[e] = length
        energy[e] = 0.5 * ea[e] * rest * strain * strain + 0.5 * (dt1 * m1 + dt2 * m2)

        stiff_axial = ea[e] / rest
        nl = n_axial * length
        sc2 = stiff_axial * length * length
        dmat[0, 0] = stiff_axial * one_q * one_q
        dmat[0, 1] = dmat[1, 0] = stiff_axial * one_q * length * q1 + n_axial * q1
        dmat[0, 2] = dmat[2, 0] = stiff_axial * one_q * length * q2 + n_axial * q2
        dmat[1, 1] = k11 + sc2 * q1 * q1 + nl * (4.0 / 30.0)
        dmat[2, 2] = k22 + sc2 * q2 * q2 + nl * (4.0 / 30.0)
        dmat[1, 2] = dmat[2, 1] = k12 + sc2 * q1 * q2 - nl / 30.0
        dmat[3, 3] = p_l / length
        dmat[0, 3] = dmat[3, 0] = p_t / length
        dmat[1, 3] = dmat[3, 1] = dmat[2, 3] = dmat[3, 2] = 0.0
        zc, zs = s / length, -c / length
        bmat[0, 0], bmat[0, 1], bmat[0, 2] = -c, -s, 0.0
        bmat[0, 3], bmat[0, 4], bmat[0, 5] = c, s, 0.0
        for r in (1, 2):
            bmat[r, 0], bmat[r, 1], bmat[r, 3], bmat[r, 4] = -zc, -zs, zc, zs
        bmat[1, 2], bmat[1, 5] = 1.0, 0.0
        bmat[2, 2], bmat[2, 5] = 0.0, 1.0
        bmat[3, 0], bmat[3, 1], bmat[3, 2] = s, -c, 0.0
        bmat[3, 3], bmat[3, 4], bmat[3, 5] = -s, c, 0.0
        for r in range(4):
            for j in range(6):
                acc = 0.0
                for k in range(4):
                    acc += dmat[r, k] * bmat[k, j]
                db[r, j] = acc
        for a in range(6):
            for b in range(a + 1):
                acc = 0.0
                for r in range(4):
                    acc += bmat[r, a] * db[r, b]
                band[a - b, base + b] += acc


@njit(cache=True, nogil=True)
def _control(xy, psi, h, e, out):  # pragma: no cover - compiled
    out[0], out[1] = xy[e, 0], xy[e, 1]
    out[2], out[3] = h[e] * math.cos(psi[e]), h[e] * math.sin(psi[e])
    out[4], out[5] = xy[e + 1, 0], xy[e + 1, 1]
    out[6], out[7] = h[e] * math.cos(psi[e + 1]), h[e] * math.sin(psi[e + 1])


@njit(cache=True, nogil=True)
def _weights(xi, w):  # pragma: no cover - compiled
    x2 = xi * xi
    x3 = x2 * xi
    w[0, 0], w[0, 1], w[0, 2], w[0, 3] = 1 - 3 * x2 + 2 * x3, xi - 2 * x2 + x3, \
        3 * x2 - 2 * x3, x3 - x2
    w[1, 0], w[1, 1], w[1, 2], w[1, 3] = 6 * (x2 - xi), 1 - 4 * xi + 3 * x2, 6 * (xi - x2), \
        3 * x2 - 2 * xi
    w[2, 0], w[2, 1], w[2, 2], w[2, 3] = 12 * xi - 6, 6 * xi - 4, 6 - 12 * xi, 6 * xi - 2


@njit(cache=True, nogil=True)
def _point(w, row, c):  # pragma: no cover - compiled
    return (w[row, 0] * c[0] + w[row, 1] * c[2] + w[row, 2] * c[4] + w[row, 3] * c[6],
            w[row, 0] * c[1] + w[row, 1] * c[3] + w[row, 2] * c[5] + w[row, 3] * c[7])


@njit(cache=True, nogil=True)
def _on_dofs(w, row, vx, vy, c, scale, out, k):  # pragma: no cover - compiled
    """out[k] += scale * d(v . x~)/d(dofs), x~ the Hermite point of weights w[row]."""
    out[k, 0] += scale * w[row, 0] * vx
    out[k, 1] += scale * w[row, 0] * vy
    out[k, 2] += scale * w[row, 1] * (vy * c[2] - vx * c[3])
    out[k, 3] += scale * w[row, 2] * vx
    out[k, 4] += scale * w[row, 2] * vy
    out[k, 5] += scale * w[row, 3] * (vy * c[6] - vx * c[7])


@njit(cache=True, nogil=True)
def contact_system(s_nodes, h, xy, psi, normals, points, s_start, sliding, iterations, gap,
                   element, gradient, hessian_rot, s_out, xy_out, slide, force_shift,
                   normal_slope):  # pragma: no cover - compiled
    """contact_terms of contact.py into the given arrays (k contacts): each sliding contact's
    material point is the wire's closest point to its wall point, by Newton along the cubic
    Hermite curve from s_start (crossing elements as needed, never onto the clamped base)."""
    last = len(s_nodes) - 2
    c = np.zeros(8)
    w = np.zeros((3, 4))
    gradient[:, :] = 0.0
    slide[:, :] = 0.0
    force_shift[:, :] = 0.0
    for i in range(len(s_start)):
        nx, ny = normals[i, 0], normals[i, 1]
        px, py = points[i, 0], points[i, 1]
        s0 = s_start[i]
        e = np.searchsorted(s_nodes, s0, side="right") - 1
        e = min(max(e, 0), last)
        xi = (s0 - s_nodes[e]) / (s_nodes[e + 1] - s_nodes[e])
        xi = min(max(xi, 0.0), 1.0)
        _control(xy, psi, h, e, c)
        slides = sliding[i]
        x = y = dx = dy = ddx = ddy = rx = ry = 0.0
        done = False
        for _ in range(iterations if slides else 1):
            _weights(xi, w)
            x, y = _point(w, 0, c)
            dx, dy = _point(w, 1, c)
            ddx, ddy = _point(w, 2, c)
            rx, ry = x - px, y - py
            if not slides:
                done = True
                break
            slope = dx * rx + dy * ry
            curvature = dx * dx + dy * dy + ddx * rx + ddy * ry
            step = -slope / curvature if curvature > 0 else -math.copysign(0.5, slope)
            step = min(max(step, -1.0), 1.0)
            if abs(step) < 1e-9:
                done = True
                break
            new = xi + step
            if new < 0.0 and e > 0:
                e, xi = e - 1, max(new + 1.0, 0.0)
                _control(xy, psi, h, e, c)
            elif new > 1.0 and e < last:
                e, xi = e + 1, min(new - 1.0, 1.0)
                _control(xy, psi, h, e, c)
            elif e == 0 and new < 1e-9:
                xi = 1e-9
            else:
                xi = min(max(new, 0.0), 1.0)
        if not done:
            _weights(xi, w)
            x, y = _point(w, 0, c)
            dx, dy = _point(w, 1, c)
            ddx, ddy = _point(w, 2, c)
            rx, ry = x - px, y - py
        hessian_rot[i, 0] = -w[0, 1] * (nx * c[2] + ny * c[3])
        hessian_rot[i, 1] = -w[0, 3] * (nx * c[6] + ny * c[7])
        phi_xi = dx * dx + dy * dy + ddx * rx + ddy * ry
        at_end = (e == last and xi >= 1.0) or (e == 0 and xi <= 1e-9)
        if slides and not at_end and abs(phi_xi) >= 1e-12:
            _on_dofs(w, 1, rx, ry, c, 1.0 / phi_xi, slide, i)
            _on_dofs(w, 0, dx, dy, c, 1.0 / phi_xi, slide, i)
        element[i] = e
        gap[i] = nx * rx + ny * ry
        _on_dofs(w, 0, nx, ny, c, 1.0, gradient, i)
        s_out[i] = s_nodes[e] + xi * h[e]
        xy_out[i, 0], xy_out[i, 1] = x, y
        _on_dofs(w, 1, nx, ny, c, 1.0, force_shift, i)
        normal_slope[i] = nx * dx + ny * dy


@njit(cache=True, nogil=True)
def band_cholesky_solve(band, rhs):  # pragma: no cover - compiled
    """Solve K X = rhs in place for a symmetric positive definite K held in lower pb band
    storage (band[i - j, j] = K[i, j], half-bandwidth band.shape[0] - 1), band overwritten by
    its Cholesky factor. Returns 0, or j + 1 when the leading minor of order j + 1 is not
    positive definite (then rhs is unchanged and the caller falls back to LU)."""
    p = band.shape[0] - 1
    n = band.shape[1]
    for j in range(n):
        acc = band[0, j]
        for k in range(max(0, j - p), j):
            v = band[j - k, k]
            acc -= v * v
        if not acc > 0.0:
            return j + 1
        ljj = math.sqrt(acc)
        band[0, j] = ljj
        for i in range(j + 1, min(n, j + p + 1)):
            acc = band[i - j, j]
            for k in range(max(0, i - p), j):
                acc -= band[i - k, k] * band[j - k, k]
            band[i - j, j] = acc / ljj
    for col in range(rhs.shape[1]):
        for i in range(n):  # L y = b
            acc = rhs[i, col]
            for k in range(max(0, i - p), i):
                acc -= band[i - k, k] * rhs[k, col]
            rhs[i, col] = acc / band[0, i]
        for i in range(n - 1, -1, -1):  # L^T x = y
            acc = rhs[i, col]
            for k in range(i + 1, min(n, i + p + 1)):
                acc -= band[k - i, i] * rhs[k, col]
            rhs[i, col] = acc / band[0, i]
    return 0


def warm_up() -> None:
    """Compile every kernel (or load it from the on-disk cache) on a tiny problem, so that
    the first frame of a service or a container does not wait for the compiler."""
    from .contact import ContactSet, WallContact
    from .mesh import build_model, node_positions
    from .profile import ArcProfile

    model = build_model(10.0, node_positions(10.0, 4, np.zeros(0)),
                        ArcProfile.constant(100.0, 10.0), ArcProfile.constant(0.0, 10.0),
                        1.0e4, None)
    xy = np.column_stack([model.s_mm, np.zeros(model.n_nodes)])
    psi = np.zeros(model.n_nodes)
    n, e = 3 * model.n_nodes, model.n_elements
    band, residual = np.empty((6, n)), np.empty(n)
    beam_system(xy, psi, model.theta0_rad, model.arc_rest_mm, model.ea_N,
                model.bending_stiffness, residual, band, np.empty((e, 6)), np.empty(e),
                np.empty((e, 2)), np.empty(e), np.empty(e))
    band[0] += 1.0
    band_cholesky_solve(band, np.asfortranarray(np.ones((n, 2))))
    contacts = ContactSet.of((WallContact(np.array([5.0, 0.1]), np.array([0.0, -1.0]), 5.0),))
    k = 1
    contact_system(model.s_mm, model.arc0_mm, xy, psi, contacts.normals, contacts.points_mm,
                   contacts.s_guess_mm, ~contacts.held, 8, np.empty(k), np.empty(k, np.int64),
                   np.empty((k, 6)), np.empty((k, 2)), np.empty(k), np.empty((k, 2)),
                   np.empty((k, 6)), np.empty((k, 6)), np.empty(k))

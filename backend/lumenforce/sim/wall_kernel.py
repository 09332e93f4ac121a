"""The navigation physics' wall contact as one compiled pass (numba, nogil, cached on disk).

Per Newton iteration the simulator looks up the distance field at ~4 points per node, turns it
into a smoothed penalty with regularised Coulomb friction and spreads the forces and their
stiffness onto the nodes: ~40 small numpy calls in `GuidewireSimulator._contact` and
`_add_contact_stiffness`, which stay the reference (tests compare the two term by term).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FRACTIONS = np.array([0.25, 0.5, 0.75])  # contact points inside each element (besides nodes)


@njit(cache=True, nogil=True)
def contact_points(nodes, out):  # pragma: no cover - compiled
    """out (n + 3 (n - 1), 2): the nodes, then the points at each of FRACTIONS of every
    element, block by block (navigation._contact_points' order)."""
    n = nodes.shape[0]
    out[:n] = nodes
    for k in range(FRACTIONS.shape[0]):
        w = FRACTIONS[k]
        for j in range(n - 1):
            row = n + k * (n - 1) + j
            out[row, 0] = (1.0 - w) * nodes[j, 0] + w * nodes[j + 1, 0]
            out[row, 1] = (1.0 - w) * nodes[j, 1] + w * nodes[j + 1, 1]


@njit(cache=True, nogil=True)
def wall_system(points, previous, fields, grid_x, grid_y, grid_step, frame_x, frame_y, cos_a,
                sin_a, radius, penalty, onset, mu, slip_reg, force, residual,
                band):  # pragma: no cover - compiled (tested against the numpy reference)
    """Wall force on each point (k, 2) into force (access frame); minus its nodal shares into
    residual (3n,) and its stiffness (-d force / dx, the penalty's n n^T, the wall curvature
    times the force, friction's t t^T) into the lower band (6, 3n), as the numpy reference."""
    n_fields, height, width = fields.shape
    n = residual.shape[0] // 3
    for p in range(points.shape[0]):
        # the access frame -> the phantom's, where the field is
        wx = cos_a * points[p, 0] - sin_a * points[p, 1] + frame_x
        wy = sin_a * points[p, 0] + cos_a * points[p, 1] + frame_y
        col = min(max((wx - grid_x) / grid_step, 0.0), width - 1.0)
        row = min(max((wy - grid_y) / grid_step, 0.0), height - 1.0)
        j = min(int(math.floor(col)), width - 2)
        i = min(int(math.floor(row)), height - 2)
        fx, fy = col - j, row - i
        w00, w01 = (1.0 - fy) * (1.0 - fx), (1.0 - fy) * fx
        w10, w11 = fy * (1.0 - fx), fy * fx
        v = np.empty(6, dtype=np.float32)
        for f in range(n_fields):
            v[f] = np.float32(w00 * fields[f, i, j] + w01 * fields[f, i, j + 1]
                              + w10 * fields[f, i + 1, j] + w11 * fields[f, i + 1, j + 1])
        norm = max(math.hypot(v[1], v[2]), 1e-9)
        gx, gy = v[1] / norm, v[2] / norm
        # normal and curvature in the access frame: R^T n, R^T H R
        nx = cos_a * gx + sin_a * gy
        ny = -sin_a * gx + cos_a * gy
        hxx, hxy, hyy = float(v[3]), float(v[4]), float(v[5])
        a00 = cos_a * hxx + sin_a * hxy
        a01 = cos_a * hxy + sin_a * hyy
        a10 = -sin_a * hxx + cos_a * hxy
        a11 = -sin_a * hxy + cos_a * hyy
        h00 = a00 * cos_a + a01 * sin_a
        h01 = -a00 * sin_a + a01 * cos_a
        h11 = -a10 * sin_a + a11 * cos_a
        z = (v[0] + radius) / onset
        force[p, 0] = force[p, 1] = 0.0
        if z < -12.0:
            continue
        soft = z if z > 30.0 else math.log1p(math.exp(min(z, 30.0)))
        fn = penalty * onset * soft
        slope = penalty / (1.0 + math.exp(-min(max(z, -50.0), 50.0)))
        force_x, force_y = -fn * nx, -fn * ny
        k00 = slope * nx * nx + fn * h00
        k01 = slope * nx * ny + fn * h01
        k11 = slope * ny * ny + fn * h11
        if mu > 0.0:
            tx, ty = -ny, nx
            slip = (points[p, 0] - previous[p, 0]) * tx + (points[p, 1] - previous[p, 1]) * ty
            root = math.sqrt(slip * slip + slip_reg * slip_reg)
            ft = -mu * fn * slip / root
            force_x += ft * tx
            force_y += ft * ty
            k_t = mu * fn * slip_reg * slip_reg / root**3
            k00 += k_t * tx * tx
            k01 += k_t * tx * ty
            k11 += k_t * ty * ty
        force[p, 0], force[p, 1] = force_x, force_y
        if p < n:
            _node_share(p, 1.0, force_x, force_y, k00, k01, k11, residual, band)
            continue
        block, e = (p - n) // (n - 1), (p - n) % (n - 1)
        w = FRACTIONS[block]
        _node_share(e, 1.0 - w, force_x, force_y, k00, k01, k11, residual, band)
        _node_share(e + 1, w, force_x, force_y, k00, k01, k11, residual, band)
        q = w * (1.0 - w)  # K[node e + 1, node e]
        d = 3 * e
        band[3, d] += q * k00
        band[3, d + 1] += q * k11
        band[4, d] += q * k01
        band[2, d + 1] += q * k01


@njit(cache=True, nogil=True)
def _node_share(node, w, force_x, force_y, k00, k01, k11, residual,
                band):  # pragma: no cover - compiled
    """A point's force at weight w on a node (subtracted: the residual is internal minus wall
    force) and its stiffness at weight w^2 on the node's diagonal block."""
    d = 3 * node
    residual[d] -= w * force_x
    residual[d + 1] -= w * force_y
    ww = w * w
    band[0, d] += ww * k00
    band[0, d + 1] += ww * k11
    band[1, d] += ww * k01


def warm_up() -> None:
    """Compile the kernels (or load them from the on-disk cache) on a tiny problem."""
    nodes = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    points = np.empty((3 + 3 * 2, 2))
    contact_points(nodes, points)
    fields = np.zeros((6, 4, 4), dtype=np.float32)
    wall_system(points, points, fields, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.4, 100.0, 0.01,
                0.05, 0.02, np.empty((9, 2)), np.zeros(9), np.zeros((6, 9)))

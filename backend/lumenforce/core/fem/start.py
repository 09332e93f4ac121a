"""Start states for Newton: the rest shape, a geometric guess through the measured points, or an
earlier result (warm start).

The inverse problem has more than one equilibrium: ramping the prescribed points in straight
lines from the rest shape squeezes a nearly inextensible wire and can buckle it onto a wrong
branch. Starting from a curve that already passes through the measured points at their arc
lengths keeps the solve on the physical branch, the one whose shape is the measured one.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from ...errors import CaseError
from .mesh import BeamModel, bowing
from .profile import integrate_tangent


def rest_state(model: BeamModel) -> tuple[np.ndarray, np.ndarray]:
    return model.rest_xy_mm.copy(), model.rest_angle_rad.copy()


def _continue_tip(model: BeamModel, xy: np.ndarray, psi: np.ndarray, first: int) -> None:
    """Fill nodes from index `first` on by following the rest curvature from node first-1."""
    if first >= model.n_nodes:
        return
    s = model.s_mm
    offset = psi[first - 1] - model.rest_angle(s[first - 1])
    psi[first:] = model.rest_angle(s[first:]) + offset
    chords = integrate_tangent(lambda q: model.rest_angle(q) + offset, s[first - 1:-1], s[first:])
    xy[first:] = xy[first - 1] + np.cumsum(chords, axis=0)


def geometric_state(model: BeamModel, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A smooth curve through the base (tangent +x) and the (k, 3) [s, x, y] points.

    Nodes beyond the last point follow the rest shape from there on.
    """
    if len(points) == 0:
        return rest_state(model)
    order = np.argsort(points[:, 0])
    knots = np.concatenate(([0.0], points[order, 0]))
    xs = np.concatenate(([0.0], points[order, 1]))
    ys = np.concatenate(([0.0], points[order, 2]))
    spline_x = CubicSpline(knots, xs, bc_type=((1, 1.0), (2, 0.0)))
    spline_y = CubicSpline(knots, ys, bc_type=((1, 0.0), (2, 0.0)))
    s = model.s_mm
    inside = s <= knots[-1] + 1e-12
    xy = np.empty((model.n_nodes, 2))
    psi = np.empty(model.n_nodes)
    xy[inside, 0] = spline_x(s[inside])
    xy[inside, 1] = spline_y(s[inside])
    psi[inside] = np.unwrap(np.arctan2(spline_y(s[inside], 1), spline_x(s[inside], 1)))
    _continue_tip(model, xy, psi, int(inside.sum()))
    return _inextensible_fit(model, xy, psi, points)


def _chord_lengths(model: BeamModel, xy: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Chord lengths at which each element of this shape has zero axial strain."""
    d = xy[1:] - xy[:-1]
    beta = np.arctan2(d[:, 1], d[:, 0])
    t1, t2 = psi[:-1] - beta, psi[1:] - beta
    th = model.theta0_rad
    return model.chord0_mm * (1.0 + bowing(th[:, 0], th[:, 1])) / (1.0 + bowing(t1, t2))


def _inextensible_fit(model: BeamModel, xy: np.ndarray, psi: np.ndarray, points: np.ndarray,
                      iterations: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Bend the guess (minimum-norm change of chord angles, Gauss-Newton) so that it passes
    through the points while every element keeps its unstrained length.

    A spline through measured points is a few parts per thousand too long or short; on a wire
    with EA/EI ~ 1e4 per element that is an axial force hundreds of times the contact forces,
    which costs Newton a dozen oscillating iterations. The fitted guess starts it in bending only.
    """
    lengths = _chord_lengths(model, xy, psi)
    d = xy[1:] - xy[:-1]
    beta = np.arctan2(d[:, 1], d[:, 0])
    s_nodes = model.s_mm
    j = np.clip(np.searchsorted(s_nodes, points[:, 0], side="right") - 1, 0, model.n_elements - 1)
    frac = (points[:, 0] - s_nodes[j]) / model.arc0_mm[j]
    n_el = model.n_elements
    weight = (np.arange(n_el)[None, :] < j[:, None]).astype(float)
    weight[np.arange(len(j)), j] = frac
    beta_start = beta.copy()
    for _ in range(iterations):
        chords = lengths[:, None] * np.column_stack([np.cos(beta), np.sin(beta)])
        nodes = np.vstack([[0.0, 0.0], np.cumsum(chords, axis=0)])
        at = nodes[j] + frac[:, None] * chords[j]
        miss = (points[:, 1:3] - at).ravel()
        if np.abs(miss).max() < 1e-12 * model.length_mm:
            break
        jac = np.empty((2 * len(j), n_el))
        jac[0::2] = -weight * chords[None, :, 1]
        jac[1::2] = weight * chords[None, :, 0]
        beta = beta + jac.T @ np.linalg.lstsq(jac @ jac.T, miss, rcond=None)[0]
    chords = lengths[:, None] * np.column_stack([np.cos(beta), np.sin(beta)])
    xy = np.vstack([[0.0, 0.0], np.cumsum(chords, axis=0)])
    turn = beta - beta_start
    psi = psi.copy()
    psi[1:-1] += 0.5 * (turn[:-1] + turn[1:])
    psi[-1] += turn[-1]
    return xy, psi


def warm_state(model: BeamModel, initial: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate an earlier result's shape (any mesh or length) onto this mesh."""
    try:
        shape = np.asarray(initial["shape"], dtype=float)  # list of rows, or an (n, 4) array
    except (KeyError, TypeError, ValueError) as exc:
        raise CaseError("initial.shape", "must be the 'shape' list [[s, x, y, phi], ...] of an "
                        "earlier result") from exc
    if shape.ndim != 2 or shape.shape[1] != 4 or len(shape) < 2:
        raise CaseError("initial.shape", "must have at least two rows [s_mm, x_mm, y_mm, phi_rad]")
    if not np.all(np.isfinite(shape)) or np.any(np.diff(shape[:, 0]) <= 0):
        raise CaseError("initial.shape", "must be finite with strictly increasing s_mm")
    s = model.s_mm
    if len(shape) == len(s) and np.array_equal(shape[:, 0], s):  # same mesh: take it as is
        return shape[:, 1:3].copy(), shape[:, 3].copy()
    inside = s <= shape[-1, 0]
    xy = np.empty((model.n_nodes, 2))
    psi = np.empty(model.n_nodes)
    xy[inside], psi[inside] = hermite_resample(shape, s[inside])
    xy[0], psi[0] = 0.0, 0.0
    _continue_tip(model, xy, psi, int(inside.sum()))
    return _unstrained(model, xy, psi), psi


def _unstrained(model: BeamModel, xy: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """The same chord directions with every element at its unstrained length: resampling a
    curve misplaces nodes by ~1e-5 mm, which EA/h turns into a tenth of a newton."""
    d = xy[1:] - xy[:-1]
    unit = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    return np.vstack([[0.0, 0.0], np.cumsum(unit * _chord_lengths(model, xy, psi)[:, None],
                                            axis=0)])


def hermite_resample(shape: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions on the cubic Hermite curve through the old nodes and their tangents, so that a
    resampled shape keeps its arc lengths (a chord interpolation would shorten a bent wire)."""
    old_s = shape[:, 0]
    i = np.minimum(np.maximum(np.searchsorted(old_s, s, side="right") - 1, 0), len(old_s) - 2)
    h = old_s[i + 1] - old_s[i]
    xi = (s - old_s[i]) / h
    x2, x3 = xi * xi, xi * xi * xi
    h00, h10, h01, h11 = 1 - 3 * x2 + 2 * x3, xi - 2 * x2 + x3, 3 * x2 - 2 * x3, -x2 + x3
    p0, p1 = shape[i, 1:3], shape[i + 1, 1:3]
    t0 = np.stack([np.cos(shape[i, 3]), np.sin(shape[i, 3])], axis=1) * h[:, None]
    t1 = np.stack([np.cos(shape[i + 1, 3]), np.sin(shape[i + 1, 3])], axis=1) * h[:, None]
    xy = h00[:, None] * p0 + h10[:, None] * t0 + h01[:, None] * p1 + h11[:, None] * t1
    psi = (1 - xi) * shape[i, 3] + xi * shape[i + 1, 3]
    return xy, psi

"""Frictionless wall contacts: where the wire touches the wall, and the constraint terms.

The wall near a measured contact is the line through P with unit normal n (into the lumen). The
wall pushes the wire with lambda*n and only the displacement along n is imposed: the wire is
free to slide along the wall, so a position error along the wire (where a nearly inextensible
wire turns millimetre fractions into large axial forces) costs nothing. Where on the wire the
contact sits is found with the solve: the material point is the wire's closest point to P,
updated every Newton iteration; at equilibrium the wire passes through P there, and the force
is exactly normal to the wall.

Between nodes the wire is the cubic Hermite curve through the nodal positions and tangents
(scaled by the element's arc length), so the touching point moves continuously along it.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from .mesh import BeamModel


@dataclass(frozen=True)
class WallContact:
    """A measured contact: wall point P (mm), inward unit normal n, first-guess arc length;
    held: the touching point stays at that arc length (the wire's end pressed into the wall)
    instead of sliding to the wire's closest point to P."""

    point_mm: np.ndarray
    normal: np.ndarray
    s_guess_mm: float
    held: bool = False


@dataclass(frozen=True)
class ContactSet:
    """All contacts of a problem as arrays: wall points P (k, 2), unit normals (k, 2), first
    guesses (k,) and which are held (k,)."""

    points_mm: np.ndarray
    normals: np.ndarray
    s_guess_mm: np.ndarray
    held: np.ndarray

    @classmethod
    def of(cls, contacts: tuple[WallContact, ...]) -> ContactSet:
        return cls(np.array([c.point_mm for c in contacts], dtype=float).reshape(-1, 2),
                   np.array([c.normal for c in contacts], dtype=float).reshape(-1, 2),
                   np.array([c.s_guess_mm for c in contacts], dtype=float),
                   np.array([c.held for c in contacts], dtype=bool))

    def __len__(self) -> int:
        return len(self.s_guess_mm)


@dataclass(frozen=True)
class ContactTerms:
    """Linearised constraints at the material points (arrays over the k contacts): gaps
    n.(x - P) (k,) in mm, DOFs (k, 6) and gradients (k, 6) on each point's element, the
    Hessian's two nonzero (rotation-rotation) entries (k, 2), and where the points are."""

    gap_mm: np.ndarray
    dofs: np.ndarray
    gradient: np.ndarray
    hessian_rot: np.ndarray
    s_mm: np.ndarray
    xy_mm: np.ndarray
    # consistent linearisation of the sliding material point xi(u) (closest point to P):
    # d xi = -slide . du; the constraint row gains -normal_slope * slide, the tangent
    # +lambda * force_shift slide^T
    slide: np.ndarray  # (k, 6)
    force_shift: np.ndarray  # (k, 6): d(gradient)/d xi
    normal_slope: np.ndarray  # (k,): n . dx/dxi


def _element_of(s_nodes: list[float], s_mm: float) -> tuple[int, float]:
    """Element and local coordinate of arc length s_mm (clamped to the wire)."""
    e = min(max(bisect_right(s_nodes, s_mm) - 1, 0), len(s_nodes) - 2)
    h = s_nodes[e + 1] - s_nodes[e]
    return e, min(max((s_mm - s_nodes[e]) / h, 0.0), 1.0)


class _Curve:
    """The wire as cubic Hermite segments through the nodes (positions, tangents times the
    element length), evaluated in plain floats: a handful of contacts is cheaper that way
    than as numpy arrays."""

    def __init__(self, model: BeamModel, xy: np.ndarray, psi: np.ndarray) -> None:
        self.s = model.s_mm.tolist()
        self.h = model.arc0_mm.tolist()
        self.xy = xy
        self.psi = psi
        self.last = model.n_elements - 1

    def control(self, e: int) -> tuple[float, ...]:
        (x1, y1), (x2, y2) = self.xy[e:e + 2].tolist()
        p1, p2 = self.psi[e:e + 2].tolist()
        h = self.h[e]
        return (x1, y1, h * math.cos(p1), h * math.sin(p1),
                x2, y2, h * math.cos(p2), h * math.sin(p2))

    @staticmethod
    def weights(xi: float) -> tuple[tuple[float, ...], ...]:
        x2 = xi * xi
        x3 = x2 * xi
        return ((1 - 3 * x2 + 2 * x3, xi - 2 * x2 + x3, 3 * x2 - 2 * x3, x3 - x2),
                (6 * (x2 - xi), 1 - 4 * xi + 3 * x2, 6 * (xi - x2), 3 * x2 - 2 * xi),
                (12 * xi - 6, 6 * xi - 4, 6 - 12 * xi, 6 * xi - 2))

    @staticmethod
    def point(w: tuple[float, ...], c: tuple[float, ...]) -> tuple[float, float]:
        return (w[0] * c[0] + w[1] * c[2] + w[2] * c[4] + w[3] * c[6],
                w[0] * c[1] + w[1] * c[3] + w[2] * c[5] + w[3] * c[7])


def contact_terms(model: BeamModel, xy: np.ndarray, psi: np.ndarray, contacts: ContactSet,
                  s_start_mm: np.ndarray, slide: bool = True, iterations: int = 8
                  ) -> ContactTerms:
    """Constraint terms of every contact at its material point.

    With `slide`, the material point of a contact that is not held is the wire's closest
    point to the wall point P, found by Newton on t.(x(s) - P) = 0 from s_start_mm (moving
    across elements as needed, never onto the clamped base); otherwise it is the material
    point at s_start_mm itself.
    """
    curve = _Curve(model, xy, psi)
    rows: list[tuple] = []
    sliding = (~contacts.held).tolist() if slide else [False] * len(contacts)
    for (nx, ny), (px, py), s0, slides in zip(
            contacts.normals.tolist(), contacts.points_mm.tolist(),
            np.asarray(s_start_mm, dtype=float).tolist(), sliding, strict=True):
        e, xi = _element_of(curve.s, s0)
        c = curve.control(e)
        for _ in range(iterations if slides else 1):
            w0, w1, w2 = curve.weights(xi)
            x, y = curve.point(w0, c)
            dx, dy = curve.point(w1, c)
            ddx, ddy = curve.point(w2, c)
            rx, ry = x - px, y - py
            if not slides:
                break
            slope = dx * rx + dy * ry
            curvature = dx * dx + dy * dy + ddx * rx + ddy * ry
            step = -slope / curvature if curvature > 0 else -math.copysign(0.5, slope)
            step = min(max(step, -1.0), 1.0)
            if abs(step) < 1e-9:
                break
            new = xi + step
            if new < 0.0 and e > 0:
                e, xi = e - 1, max(new + 1.0, 0.0)
                c = curve.control(e)
            elif new > 1.0 and e < curve.last:
                e, xi = e + 1, min(new - 1.0, 1.0)
                c = curve.control(e)
            elif e == 0 and new < 1e-9:
                xi = 1e-9
            else:
                xi = min(max(new, 0.0), 1.0)
        else:
            w0, w1, w2 = curve.weights(xi)
            x, y = curve.point(w0, c)
            dx, dy = curve.point(w1, c)
            ddx, ddy = curve.point(w2, c)
            rx, ry = x - px, y - py
        hess = (-(w0[1]) * (nx * c[2] + ny * c[3]), -(w0[3]) * (nx * c[6] + ny * c[7]))
        phi_xi = dx * dx + dy * dy + ddx * rx + ddy * ry
        at_end = (e == curve.last and xi >= 1.0) or (e == 0 and xi <= 1e-9)
        if not slides or at_end or abs(phi_xi) < 1e-12:
            glide = [0.0] * 6
        else:
            glide = [(a + b) / phi_xi for a, b in zip(_on_dofs(w1, rx, ry, c),
                                                       _on_dofs(w0, dx, dy, c), strict=True)]
        rows.append((e, nx * rx + ny * ry, _on_dofs(w0, nx, ny, c), hess,
                     curve.s[e] + xi * curve.h[e], (x, y), glide, _on_dofs(w1, nx, ny, c),
                     nx * dx + ny * dy))
    k = len(rows)
    cols = list(zip(*rows, strict=True)) if k else [()] * 9
    elements = np.array(cols[0], dtype=int)
    return ContactTerms(np.array(cols[1], dtype=float), 3 * elements[:, None] + _SIX,
                        np.array(cols[2], dtype=float).reshape(k, 6),
                        np.array(cols[3], dtype=float).reshape(k, 2),
                        np.array(cols[4], dtype=float),
                        np.array(cols[5], dtype=float).reshape(k, 2),
                        np.array(cols[6], dtype=float).reshape(k, 6),
                        np.array(cols[7], dtype=float).reshape(k, 6),
                        np.array(cols[8], dtype=float))


def _on_dofs(w: tuple[float, ...], vx: float, vy: float, c: tuple[float, ...]) -> list[float]:
    """Derivative of v . x~ over the element's 6 DOFs, x~ = sum w_i * control_i, v fixed."""
    return [w[0] * vx, w[0] * vy, w[1] * (vy * c[2] - vx * c[3]),
            w[2] * vx, w[2] * vy, w[3] * (vy * c[6] - vx * c[7])]


_SIX = np.arange(6)[None, :]

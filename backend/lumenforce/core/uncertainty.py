"""How sure each contact force is: a 90 % interval of its magnitude (pure: numpy in and out).

The error sources, each measured in the frame it applies to:
- the wire's position across the wall at each contact (what the contact's deflection is made
  of): the centerline's scatter about a smooth curve, from its fourth differences (they cancel
  any cubic, so the wire's own bending does not count as noise), and the model's misfit of the
  measured wire (its RMSE: where the model cannot follow the measurement, the measurement or
  the model is off by about that much);
- the normal at each contact: the wire's normal from a short chord of noisy points, and its
  turn over a misplacement of the touch along the wire (the wire's curvature there; at a
  tip the wall's): large where the wire bends around a corner or a branch's lip;
- the base tangent: the least-squares error of the base fit's derivative for that scatter;
- the guidewire's EI: `[guidewire] ei_tolerance`, the relative half-width of the 90 % range
  of the true EI around the profile;
- the inverse model's own error, a fraction of the force: what the sources above do not see
  (the wall friction the frictionless inverse leaves out, the segmentation's bias where the
  wire's blur meets the wall's, the mesh). Larger for a tip pressed end-on into the wall
  (MODEL_REL_SIGMA_TIP: its force is mostly axial and bends the wire little, so the shape
  says less about it) than along the wire (MODEL_REL_SIGMA_ALONG). These two are the
  calibrated constants: measured on the digital twin's trials (the README gives the coverage
  they yield, per force band).

They are propagated by linearisation through the solver: one finite-difference re-solve per
source (the wall point moved along its normal by its error, the normal turned by its error,
the base turned by its error), each a few warm Newton iterations from the frame's solution on
its mesh. At a prescribed displacement the forces scale with the stiffness, so EI enters
exactly as a relative term. The sources are independent: their variances add.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .fem.case import BeamCase
from .fem.solve import resolve_near
from .inverse import InverseFit
from .model_prep import MeasuredWire, base_angle_sigma_rad
from .segmentation.contacts import TANGENT_HALF_PX
from .segmentation.types import ImageContact, VesselBoundary

Z90 = 1.6448536269514722  # the standard normal's 95 % quantile: a central 90 % interval
MIN_POSITION_MM = 0.005  # below this the centerline's scatter is subpixel rounding
MIN_NORMAL_RAD = math.radians(1.0)  # a straight wall's normal is known to about a degree
# calibrated on 6 twin trials (910 contacts, 257 of them end-on tips): end-on tips' median
# error was 13 %, the others' 7.6 %
MODEL_REL_SIGMA_ALONG = 0.08
MODEL_REL_SIGMA_TIP = 0.15
NORMAL_SPREAD_PX = 12.0  # radius around a touching point whose wall normals are compared
SAME_WALL_COS = 0.5  # normals of one wall's points agree with the contact's by more than this


@dataclass(frozen=True)
class FrameErrors:
    """One frame's 1-sigma errors: the wire's position at the contacts (mm), each measured
    contact's normal (rad), the base tangent (rad), EI's 90 % relative tolerance, and each
    measured contact's model error (1-sigma, relative to its force; none: 0)."""

    position_mm: float
    normal_rad: tuple[float, ...]
    base_angle_rad: float
    ei_tolerance: float
    model_rel: tuple[float, ...] = ()


def centerline_scatter_mm(centerline_mm: np.ndarray) -> float:
    """1-sigma scatter (mm) of centerline points across the wire about a smooth curve: the
    robust spread of their fourth differences across the local tangent (70 sigma^2 for
    independent errors; zero for any cubic)."""
    pts = np.asarray(centerline_mm, dtype=float)
    if len(pts) < 7:
        return math.nan
    d4 = pts[:-4] - 4 * pts[1:-3] + 6 * pts[2:-2] - 4 * pts[3:-1] + pts[4:]
    tangent = pts[3:-1] - pts[1:-3]
    tangent /= np.maximum(np.hypot(*tangent.T), 1e-12)[:, None]
    across = d4[:, 0] * -tangent[:, 1] + d4[:, 1] * tangent[:, 0]
    return float(1.4826 * np.median(np.abs(across)) / math.sqrt(70.0))


def normal_sigma_rad(boundary: VesselBoundary, contact: ImageContact,
                     centerline_px: np.ndarray, position_px: float) -> float:
    """1-sigma error (rad) of a contact's normal: the normal of a chord of 2 TANGENT_HALF_PX
    whose ends are off by position_px, and the turn of that normal over a misplacement of the
    touch by TANGENT_HALF_PX along the wire: the wire's curvature there (at a tip, the wall's,
    whose normal is used), small along a smooth wall, large where the wire bends around a
    corner or an ostium's lip."""
    chord = math.sqrt(2.0) * position_px / (2.0 * TANGENT_HALF_PX)
    if contact.at_tip:
        per_px = _wall_turn_per_px(boundary, contact)
    else:
        per_px = _wire_turn_per_px(centerline_px, contact.index)
    return max(math.hypot(chord, per_px * TANGENT_HALF_PX), MIN_NORMAL_RAD)


def _wire_turn_per_px(points: np.ndarray, k: int) -> float:
    """|curvature| (rad/px) of a centerline at sample k: the turn between its chords of
    2 TANGENT_HALF_PX before and after k, over their mid-point distance."""
    s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))))
    span = 2.0 * TANGENT_HALF_PX
    lo = int(np.searchsorted(s, s[k] - span))
    hi = min(int(np.searchsorted(s, s[k] + span)), len(points) - 1)
    if lo >= k or hi <= k:
        return 0.0
    a, b = points[k] - points[lo], points[hi] - points[k]
    turn = abs(math.atan2(a[0] * b[1] - a[1] * b[0], float(a @ b)))
    return turn / max(0.5 * (s[hi] - s[lo]), 1.0)


def _wall_turn_per_px(boundary: VesselBoundary, contact: ImageContact) -> float:
    """|turn| (rad/px) of the wall's normal across a touching point: between the mean normals
    of the same wall's points on either side within NORMAL_SPREAD_PX."""
    if boundary.lumen_side is None or not len(boundary.points_px):
        return 0.0
    wall = np.asarray(contact.wall_px, float)
    points, normals = _wall_near(boundary, wall, NORMAL_SPREAD_PX)
    n = np.asarray(contact.normal, float)
    same = normals @ n > SAME_WALL_COS
    points, normals = points[same], normals[same]
    u = (points - wall) @ np.array([-n[1], n[0]])
    before, after = u < -0.5, u > 0.5
    if before.sum() < 3 or after.sum() < 3:
        return 0.0
    a, b = normals[before].mean(axis=0), normals[after].mean(axis=0)
    turn = abs(math.atan2(a[0] * b[1] - a[1] * b[0], float(a @ b)))
    return turn / max(float(u[after].mean() - u[before].mean()), 1.0)


def _wall_near(boundary: VesselBoundary, centre_px: np.ndarray, radius_px: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """The boundary points (n, 2) within radius_px of a point, and their lumen-side normals."""
    assert boundary.lumen_side is not None
    h, w = boundary.shape
    r = int(math.ceil(radius_px))
    cx, cy = (int(round(float(v))) for v in centre_px)
    x0, y0, x1, y1 = max(cx - r, 0), max(cy - r, 0), min(cx + r + 1, w), min(cy + r + 1, h)
    if x0 >= x1 or y0 >= y1:
        return np.zeros((0, 2)), np.zeros((0, 2))
    ys, xs = np.nonzero(boundary.edges[y0:y1, x0:x1])
    index = np.unique(boundary.nearest[ys + y0, xs + x0])
    near = index[np.hypot(*(boundary.points_px[index] - centre_px).T) <= radius_px]
    return boundary.points_px[near], boundary.lumen_side[near]


def frame_errors(measured: MeasuredWire, fit: InverseFit, seg_contacts: Sequence[ImageContact],
                 centerline_px: np.ndarray, boundary: VesselBoundary, mm_per_px: float,
                 ei_tolerance: float) -> FrameErrors:
    """The error sources of one frame: the centerline's scatter combined with the model's
    misfit, each measured contact's normal error (normal_sigma_rad; `seg_contacts` in the
    order of measured.contacts), the base fit's tangent error."""
    scatter = centerline_scatter_mm(measured.centerline_mm)
    scatter = MIN_POSITION_MM if not math.isfinite(scatter) else max(scatter, MIN_POSITION_MM)
    position = math.hypot(scatter, fit.rmse_mm if math.isfinite(fit.rmse_mm) else 0.0)
    base = base_angle_sigma_rad(measured.centerline_mm, measured.s_mm, scatter,
                                proximal_mm=measured.proximal_mm)
    position_px = position / max(mm_per_px, 1e-12)
    return FrameErrors(position, tuple(normal_sigma_rad(boundary, c, centerline_px,
                                                        position_px) for c in seg_contacts),
                       base if math.isfinite(base) else 0.0, float(ei_tolerance),
                       tuple(MODEL_REL_SIGMA_TIP if c.at_tip else MODEL_REL_SIGMA_ALONG
                             for c in seg_contacts))


def _rotated(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]])


def _variants(case: BeamCase, pin_normals: np.ndarray, errors: FrameErrors,
              wall_sources: list[int]) -> list[BeamCase]:
    """The perturbed cases (base frame), each by one source's 1-sigma error: every wall point
    moved along its normal, every pinned point along its wall normal, every wall normal
    turned, the base turned (every point and normal turned the other way about the base)."""
    variants: list[BeamCase] = []
    h = errors.position_mm
    for j in range(len(case.contacts)):
        contacts = case.contacts.copy()
        contacts[j, 1:3] += h * contacts[j, 3:5]
        variants.append(replace(case, contacts=contacts))
    for j in range(len(case.prescribed)):
        prescribed = case.prescribed.copy()
        prescribed[j, 1:3] += h * pin_normals[j]
        variants.append(replace(case, prescribed=prescribed))
    for j, source in enumerate(wall_sources):
        turn = errors.normal_rad[source] if source < len(errors.normal_rad) else MIN_NORMAL_RAD
        contacts = case.contacts.copy()
        contacts[j, 3:5] = _rotated(contacts[j:j + 1, 3:5], turn)[0]
        variants.append(replace(case, contacts=contacts))
    if errors.base_angle_rad > 0.0:
        turn = -errors.base_angle_rad
        contacts = case.contacts.copy()
        if len(contacts):
            contacts[:, 1:3] = _rotated(contacts[:, 1:3], turn)
            contacts[:, 3:5] = _rotated(contacts[:, 3:5], turn)
        prescribed = case.prescribed.copy()
        if len(prescribed):
            prescribed[:, 1:3] = _rotated(prescribed[:, 1:3], turn)
        variants.append(replace(case, contacts=contacts, prescribed=prescribed))
    return variants


def force_intervals(fit: InverseFit, measured: MeasuredWire, errors: FrameErrors
                    ) -> np.ndarray:
    """(k, 2) the 90 % interval [lo, hi] (N) of each used contact's force magnitude, in the
    order of fit.forces; NaN rows where a re-solve did not converge (the interval unknown)."""
    case, solved = fit.case, fit.solved
    k = len(fit.forces)
    f_now = np.array([f["f_N"] for f in fit.forces], dtype=float)
    if k == 0:
        return np.zeros((0, 2))
    n_walls = len(case.contacts)
    frame = fit.frame
    pin_sources = fit.used[n_walls:]
    pin_normals = (frame.vectors_to_local(np.array([measured.contacts[i].normal
                                                    for i in pin_sources], dtype=float))
                   if pin_sources and frame is not None else np.zeros((len(pin_sources), 2)))
    variants = _variants(case, pin_normals, errors, fit.used[:n_walls])
    model = np.array([errors.model_rel[i] if i < len(errors.model_rel) else 0.0
                      for i in fit.used])
    variance = (f_now * errors.ei_tolerance / Z90) ** 2 + (f_now * model) ** 2
    unknown = np.zeros(k, dtype=bool)
    for forces in resolve_near(case, solved, variants):
        if forces is None:
            unknown[:] = True
            continue
        variance = variance + (np.hypot(*forces.T) - f_now) ** 2  # (dF/dp sigma_p)^2: the
        # step is the source's sigma
    half = Z90 * np.sqrt(variance)
    out = np.column_stack([np.maximum(f_now - half, 0.0), f_now + half])
    out[unknown] = math.nan
    return out

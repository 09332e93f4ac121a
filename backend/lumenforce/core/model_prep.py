"""Model preparation (the seed paper's Algorithm 2): from a frame's measurements in the image's
mm frame to a solver case in the wire's base frame, and the solution back to the image frame.

The base frame has its origin at the first centerline point and its x axis along the base
tangent, fitted over the first few mm of centerline (two pixels would make the whole model
swing with a pixel of noise). The cantilever is as long as the measured wire. Each contact is
a frictionless wall contact (wall point, wall normal) or, for comparison with the paper, a
pinned point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .fem.case import BeamCase, WarmStart, parse_case
from .fem.frame import BaseFrame
from .fem.profile import ArcProfile
from .fem.solve import BeamResult

MIN_CONTACT_S_MM = 1.0  # a contact closer than this to the base sits on the clamp


@dataclass(frozen=True)
class MeasuredContact:
    """A contact in the image's mm frame: arc length from the base, the wire's position there,
    and the unit wall normal pointing into the lumen; at_tip: the wire's end touches (held at
    the end in the solve instead of sliding along the wire)."""

    s_mm: float
    point_mm: np.ndarray
    normal: np.ndarray
    at_tip: bool = False


@dataclass(frozen=True)
class MeasuredWire:
    """centerline_mm (n, 2) base first and its arc lengths s_mm (n,), with the contacts;
    proximal_mm (m, 2): the wire behind the base, nearest first (empty when not seen)."""

    centerline_mm: np.ndarray
    s_mm: np.ndarray
    contacts: tuple[MeasuredContact, ...] = field(default_factory=tuple)
    proximal_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def length_mm(self) -> float:
        return float(self.s_mm[-1])


BASE_FIT_MM = 12.0


def fit_base_frame(centerline_mm: np.ndarray, s_mm: np.ndarray,
                   fit_mm: float = BASE_FIT_MM, proximal_mm: np.ndarray | None = None
                   ) -> BaseFrame:
    """Origin at the base point and x along the base tangent, from cubic fits x(s), y(s) over
    the first fit_mm (value and derivative at s = 0). A straight-line fit would lean by half the
    angle the wire turns over that length (the clamp is where the bending moment is largest),
    and every 1e-3 rad of base angle costs about 1 % of the proximal contact forces; a cubic
    over 12 mm has a bias below 1e-4 rad on guidewire shapes. With the wire behind the base
    (proximal_mm, nearest first) the fit spans both sides, sharing the value and the tangent
    at the base but not the curvature (the clamp's moment makes it jump there): the tangent is
    then an interior derivative, several times less noisy than at a fit's end."""
    design, xy, two_sided = _base_fit(centerline_mm, s_mm, fit_mm, proximal_mm)
    if two_sided:
        coef, *_ = np.linalg.lstsq(design, xy, rcond=None)
        return BaseFrame((float(coef[0, 0]), float(coef[0, 1])),
                         math.atan2(coef[1, 1], coef[1, 0]))
    s, degree = design[:, 1], design.shape[1] - 1
    px = np.polyfit(s, xy[:, 0], degree)
    py = np.polyfit(s, xy[:, 1], degree)
    # the fit's own base point too: a noisy first sample would otherwise tilt the frame
    return BaseFrame((float(px[-1]), float(py[-1])), math.atan2(py[-2], px[-2]))


def _base_fit(centerline_mm: np.ndarray, s_mm: np.ndarray, fit_mm: float,
              proximal_mm: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, bool]:
    """fit_base_frame's least-squares problem: the design matrix (its column 1 the
    derivative at the base), the points fitted, and whether it spans both sides."""
    near = s_mm <= max(fit_mm, s_mm[min(3, len(s_mm) - 1)])
    s, pts = s_mm[near], centerline_mm[near]
    if proximal_mm is not None and len(proximal_mm) >= 3 and len(s) >= 4:
        back = np.vstack([centerline_mm[:1], proximal_mm])
        s_back = -np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(back, axis=0).T))))
        keep = (s_back >= -fit_mm) & (s_back < 0.0)
        if keep.sum() >= 4 and s_back[keep].min() <= -0.5 * fit_mm:
            u = np.concatenate([s_back[keep], s])
            ahead = (u >= 0.0).astype(float)
            design = np.column_stack([np.ones_like(u), u, u**2 * (1 - ahead), u**3 * (1 - ahead),
                                      u**2 * ahead, u**3 * ahead])
            return design, np.vstack([back[keep], pts]), True
    return np.vander(s, min(3, len(s) - 1) + 1, increasing=True), pts, False


def base_angle_sigma_rad(centerline_mm: np.ndarray, s_mm: np.ndarray, sigma_mm: float,
                         fit_mm: float = BASE_FIT_MM, proximal_mm: np.ndarray | None = None
                         ) -> float:
    """1-sigma error (rad) of fit_base_frame's tangent when every centerline point is off by
    sigma_mm across the wire: the least-squares variance of the fitted derivative."""
    design, _, _ = _base_fit(centerline_mm, s_mm, fit_mm, proximal_mm)
    if len(design) <= design.shape[1]:  # as many points as unknowns: no redundancy
        return math.inf
    gram_inv = np.linalg.pinv(design.T @ design)
    return float(sigma_mm * math.sqrt(max(gram_inv[1, 1], 0.0)))


def material_case(material: dict[str, Any], length_mm: float) -> BeamCase:
    """The material's case fields (profiles, diameter, elements...) validated once, for a wire
    of length_mm: the BeamCase build_case adds a frame's points to."""
    return parse_case({**material, "length_mm": length_mm})


def build_case(measured: MeasuredWire, material: dict[str, Any] | BeamCase, kind: str = "wall",
               initial: WarmStart | None = None, fit_mm: float = BASE_FIT_MM,
               pinned: frozenset[int] = frozenset(), frame: BaseFrame | None = None
               ) -> tuple[BeamCase, BaseFrame, list[int]]:
    """Solver case (base frame), the frame, and which measured contacts it uses (in order:
    the wall contacts, then the pinned points).

    kind "wall": frictionless wall contacts, a tip contact held at the wire's end, and the
    contacts in `pinned` as pinned points; "pinned": both coordinates of each contact's
    material point (the paper's literal boundary conditions). Contacts on the clamp (s below
    MIN_CONTACT_S_MM) or beyond the tip, and second contacts at the same arc length, are left
    out; `initial` is an earlier solution in the base frame (warm start). material: case
    fields, or their material_case for this wire's length (validated once per frame: the
    points added here are the measurement's own and are not validated again); frame: the
    base frame when already fitted to this measurement (fit_base_frame).
    """
    if kind not in ("wall", "pinned"):
        raise ValueError(f"contact kind must be 'wall' or 'pinned', got {kind!r}")
    length = measured.length_mm
    base = material if isinstance(material, BeamCase) else material_case(material, length)
    if base.length_mm != length:
        raise ValueError(f"material case for a {base.length_mm} mm wire, measured {length} mm")
    if frame is None:
        frame = fit_base_frame(measured.centerline_mm, measured.s_mm, fit_mm,
                               measured.proximal_mm)
    walls: list[int] = []
    points: list[int] = []
    seen: list[float] = []
    s_of: dict[int, float] = {}
    for i, c in enumerate(measured.contacts):
        s_mm = length if c.at_tip else c.s_mm
        if not MIN_CONTACT_S_MM <= s_mm <= length or any(abs(s_mm - s) < 1e-6 for s in seen):
            continue
        seen.append(s_mm)
        s_of[i] = float(s_mm)
        (points if kind == "pinned" or i in pinned else walls).append(i)
    contacts = np.zeros((len(walls), 5))
    if walls:
        contacts[:, 0] = [s_of[i] for i in walls]
        contacts[:, 1:3] = frame.points_to_local(
            np.array([measured.contacts[i].point_mm for i in walls], dtype=float))
        contacts[:, 3:5] = frame.vectors_to_local(
            np.array([measured.contacts[i].normal for i in walls], dtype=float))
        contacts[:, 3:] /= np.maximum(np.hypot(contacts[:, 3], contacts[:, 4]), 1e-300)[:, None]
    prescribed = np.zeros((len(points), 3))
    if points:
        prescribed[:, 0] = [s_of[i] for i in points]
        prescribed[:, 1:3] = frame.points_to_local(
            np.array([measured.contacts[i].point_mm for i in points], dtype=float))
    loads = base.loads
    if len(loads):  # material loads are given in the image frame, as the points
        loads = np.column_stack([loads[:, 0], frame.vectors_to_local(loads[:, 1:3])])
    case = replace(base, loads=loads, prescribed=prescribed, contacts=contacts,
                   contact_held=np.array([measured.contacts[i].at_tip for i in walls], bool),
                   initial=initial)
    return case, frame, walls + points


def contact_forces_world(result: BeamResult, measured: MeasuredWire, used: list[int]
                         ) -> list[dict[str, float]]:
    """Per used contact, in the image's mm frame: where (s, x, y), the wall's force on the wire
    (fx, fy, f), and its parts along the wall normal (fn, positive pushing into the lumen) and
    along the wall tangent t = n rotated by +90 degrees (ft). result: the solve of build_case's
    case, in the image frame (frame.beam_result_to_world); the pinned points are where they
    were measured."""
    n_walls = len(result.contact_s_mm)
    s_mm = np.concatenate([result.contact_s_mm, result.reaction_s_mm]).tolist()
    f_N = np.vstack([result.contact_f_N, result.reaction_f_N]).tolist()
    xy = result.contact_xy_mm.tolist()
    if len(used) != len(s_mm):
        raise ValueError(f"{len(used)} used contacts for {len(s_mm)} solved ones")
    out = []
    for k, i in enumerate(used):
        c = measured.contacts[i]
        nx, ny = float(c.normal[0]), float(c.normal[1])
        fx, fy = f_N[k]
        x, y = xy[k] if k < n_walls else (float(c.point_mm[0]), float(c.point_mm[1]))
        out.append({"s_mm": s_mm[k], "x_mm": x, "y_mm": y, "fx_N": fx, "fy_N": fy,
                    "f_N": math.hypot(fx, fy), "fn_N": fx * nx + fy * ny,
                    "ft_N": -fx * ny + fy * nx})
    return out


def shape_error(measured: MeasuredWire, shape_world: np.ndarray) -> tuple[float, float]:
    """RMSE and maximum distance (mm) between the measured centerline and the FEM shape at the
    same arc lengths (the paper's E_P, Table II)."""
    shape = np.asarray(shape_world, dtype=float)
    s = np.clip(measured.s_mm, shape[0, 0], shape[-1, 0])
    model = np.column_stack([np.interp(s, shape[:, 0], shape[:, 1]),
                             np.interp(s, shape[:, 0], shape[:, 2])])
    dist = np.hypot(*(model - measured.centerline_mm).T)
    return float(np.sqrt(np.mean(dist**2))), float(dist.max())


def contact_deflections(case: BeamCase) -> np.ndarray:
    """Deflection |P_CP - P_BC| (mm) of each contact of a base-frame case: its measured position
    against the rest position of the same arc length on the unloaded model (Eq. 1-2)."""
    items = np.vstack([case.contacts[:, :3], case.prescribed[:, :3]])
    if not len(items):
        return np.zeros(0)
    length = case.length_mm
    table = case.rest_curvature
    curvature = (ArcProfile.constant(0.0, length) if table is None
                 else ArcProfile.from_tip_table(table, length))
    grid = np.linspace(0.0, length, 2001)
    angle = curvature.integral(grid)
    ds = np.diff(grid)
    mid = 0.5 * (angle[1:] + angle[:-1])
    rest = np.column_stack([np.concatenate(([0.0], np.cumsum(np.cos(mid) * ds))),
                            np.concatenate(([0.0], np.cumsum(np.sin(mid) * ds)))])
    s = items[:, 0]
    at_rest = np.column_stack([np.interp(s, grid, rest[:, 0]), np.interp(s, grid, rest[:, 1])])
    return np.hypot(*(items[:, 1:3] - at_rest).T)

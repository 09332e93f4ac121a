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
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .fem.frame import BaseFrame, case_to_local, result_to_world
from .fem.profile import ArcProfile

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
    near = s_mm <= max(fit_mm, s_mm[min(3, len(s_mm) - 1)])
    s, pts = s_mm[near], centerline_mm[near]
    if proximal_mm is not None and len(proximal_mm) >= 3 and len(s) >= 4:
        back = np.vstack([centerline_mm[:1], proximal_mm])
        s_back = -np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(back, axis=0).T))))
        keep = (s_back >= -fit_mm) & (s_back < 0.0)
        if keep.sum() >= 4 and s_back[keep].min() <= -0.5 * fit_mm:
            u = np.concatenate([s_back[keep], s])
            xy = np.vstack([back[keep], pts])
            ahead = (u >= 0.0).astype(float)
            design = np.column_stack([np.ones_like(u), u, u**2 * (1 - ahead), u**3 * (1 - ahead),
                                      u**2 * ahead, u**3 * ahead])
            coef, *_ = np.linalg.lstsq(design, xy, rcond=None)
            return BaseFrame((float(coef[0, 0]), float(coef[0, 1])),
                             math.atan2(coef[1, 1], coef[1, 0]))
    degree = min(3, len(s) - 1)
    px = np.polyfit(s, pts[:, 0], degree)
    py = np.polyfit(s, pts[:, 1], degree)
    # the fit's own base point too: a noisy first sample would otherwise tilt the frame
    return BaseFrame((float(px[-1]), float(py[-1])), math.atan2(py[-2], px[-2]))


def build_case(measured: MeasuredWire, material: dict[str, Any], kind: str = "wall",
               initial: dict[str, Any] | None = None, fit_mm: float = BASE_FIT_MM,
               pinned: frozenset[int] = frozenset()
               ) -> tuple[dict[str, Any], BaseFrame, list[int]]:
    """Solver case (base frame), the frame, and which measured contacts it uses (in order:
    the wall contacts, then the pinned points).

    kind "wall": frictionless wall contacts, a tip contact held at the wire's end, and the
    contacts in `pinned` as pinned points; "pinned": both coordinates of each contact's
    material point (the paper's literal boundary conditions). Contacts on the clamp (s below
    MIN_CONTACT_S_MM) or beyond the tip, and second contacts at the same arc length, are left
    out; `initial` is an earlier result in the base frame (warm start).
    """
    if kind not in ("wall", "pinned"):
        raise ValueError(f"contact kind must be 'wall' or 'pinned', got {kind!r}")
    frame = fit_base_frame(measured.centerline_mm, measured.s_mm, fit_mm, measured.proximal_mm)
    length = measured.length_mm
    walls: list[tuple[int, dict[str, Any]]] = []
    points: list[tuple[int, dict[str, Any]]] = []
    seen: list[float] = []
    for i, c in enumerate(measured.contacts):
        s_mm = length if c.at_tip else c.s_mm
        if not MIN_CONTACT_S_MM <= s_mm <= length or any(abs(s_mm - s) < 1e-6 for s in seen):
            continue
        seen.append(s_mm)
        item: dict[str, Any] = {"s_mm": float(s_mm), "x_mm": float(c.point_mm[0]),
                                "y_mm": float(c.point_mm[1])}
        if kind == "pinned" or i in pinned:
            points.append((i, item))
            continue
        item.update(nx=float(c.normal[0]), ny=float(c.normal[1]))
        if c.at_tip:
            item["held"] = True
        walls.append((i, item))
    world_case: dict[str, Any] = {**material, "length_mm": length}
    if walls:
        world_case["contacts"] = [item for _, item in walls]
    if points:
        world_case["prescribed"] = [item for _, item in points]
    used = [i for i, _ in walls] + [i for i, _ in points]
    case = case_to_local(world_case, frame)
    if initial is not None:
        case["initial"] = initial
    return case, frame, used


def contact_forces_world(result: dict[str, Any], frame: BaseFrame, measured: MeasuredWire,
                         used: list[int], kind: str = "wall") -> list[dict[str, float]]:
    """Per used contact, in the image's mm frame: where (s, x, y), the wall's force on the wire
    (fx, fy, f), and its parts along the wall normal (fn, positive pushing into the lumen) and
    along the wall tangent t = n rotated by +90 degrees (ft)."""
    world = result_to_world(result, frame)
    items = (world["contact_forces"] if kind == "wall" else []) + world["reactions"]
    out = []
    for item, i in zip(items, used, strict=True):
        c = measured.contacts[i]
        n = np.asarray(c.normal, float)
        fx, fy = item["fx_N"], item["fy_N"]
        x, y = (item["x_mm"], item["y_mm"]) if "x_mm" in item else tuple(c.point_mm)
        out.append({"s_mm": float(item["s_mm"]), "x_mm": float(x), "y_mm": float(y),
                    "fx_N": fx, "fy_N": fy, "f_N": math.hypot(fx, fy),
                    "fn_N": fx * n[0] + fy * n[1], "ft_N": -fx * n[1] + fy * n[0]})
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


def contact_deflections(case: dict[str, Any]) -> np.ndarray:
    """Deflection |P_CP - P_BC| (mm) of each contact of a base-frame case: its measured position
    against the rest position of the same arc length on the unloaded model (Eq. 1-2)."""
    items = [*(case.get("contacts") or []), *(case.get("prescribed") or [])]
    if not items:
        return np.zeros(0)
    length = float(case["length_mm"])
    table = case.get("rest_curvature")
    curvature = (ArcProfile.constant(0.0, length) if not table
                 else ArcProfile.from_tip_table(np.asarray(table, float), length))
    grid = np.linspace(0.0, length, 2001)
    angle = curvature.integral(grid)
    ds = np.diff(grid)
    mid = 0.5 * (angle[1:] + angle[:-1])
    rest = np.column_stack([np.concatenate(([0.0], np.cumsum(np.cos(mid) * ds))),
                            np.concatenate(([0.0], np.cumsum(np.sin(mid) * ds)))])
    s = np.array([c["s_mm"] for c in items])
    at_rest = np.column_stack([np.interp(s, grid, rest[:, 0]), np.interp(s, grid, rest[:, 1])])
    measured = np.array([[c["x_mm"], c["y_mm"]] for c in items])
    return np.hypot(*(measured - at_rest).T)

"""Synthetic guidewire scenes with known contact forces, for benchmarks and accuracy studies.

A scene is a forward solve whose point loads are kept perpendicular to the deformed wire (a
frictionless wall can only push along its normal, and the wire is tangent to the wall where it
touches), so its loads are the exact contact forces of the inverse problem built from its shape.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.fem import solve_case
from ..core.profiles import get_profile


@dataclass(frozen=True)
class Scene:
    """material: case fields (length, profiles); contacts as the solver takes them; forces (k, 2)
    the true wall forces on the wire; shape the true [[s, x, y, phi], ...]."""

    material: dict[str, Any]
    s_mm: np.ndarray
    forces_N: np.ndarray
    contact_xy_mm: np.ndarray
    normals: np.ndarray
    shape: np.ndarray

    def contacts(self, s_offset_mm: float = 0.0) -> list[dict[str, float]]:
        return [{"s_mm": float(s + s_offset_mm), "x_mm": float(p[0]), "y_mm": float(p[1]),
                 "nx": float(n[0]), "ny": float(n[1])}
                for s, p, n in zip(self.s_mm, self.contact_xy_mm, self.normals, strict=True)]

    def prescribed(self) -> list[dict[str, float]]:
        return [{"s_mm": float(s), "x_mm": float(p[0]), "y_mm": float(p[1])}
                for s, p in zip(self.s_mm, self.contact_xy_mm, strict=True)]


DEFAULT_BENDS = ((60.0, 120.0, -0.006), (150.0, 215.0, 0.008))
DEFAULT_CONTACT_S = (90.0, 140.0, 185.0, 232.0)


def vessel_scene(
    bends: tuple[tuple[float, float, float], ...] = DEFAULT_BENDS,
    contact_s_mm: tuple[float, ...] = DEFAULT_CONTACT_S,
    profile: str = "zipwire-stiff-035",
    length_mm: float = 250.0,
    elements: int | None = None,
) -> Scene:
    """A wire pressed into a vessel with bends (s_start, s_end, curvature 1/mm) of its centreline.

    Each contact sits on the centreline at s with the wall along the centreline's tangent there,
    on whichever side pushes. The frictionless-contact inverse problem then yields an
    equilibrium: its shape, touching points and forces are the scene's ground truth (used
    for speed benchmarks and noise studies; the
    accuracy tests compare with an independent continuum solution instead).
    """
    material: dict[str, Any] = {"length_mm": length_mm, **get_profile(profile).case_fields()}
    if elements is not None:
        material["elements"] = elements
    grid = np.linspace(0.0, length_mm, 2001)
    kappa = np.zeros_like(grid)
    for s0, s1, k in bends:
        kappa[(grid >= s0) & (grid <= s1)] += k
    theta = np.concatenate(([0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * np.diff(grid))))
    xy = np.column_stack([
        np.concatenate(([0.0], np.cumsum(0.5 * (np.cos(theta[1:]) + np.cos(theta[:-1]))
                                         * np.diff(grid)))),
        np.concatenate(([0.0], np.cumsum(0.5 * (np.sin(theta[1:]) + np.sin(theta[:-1]))
                                         * np.diff(grid))))])
    s = np.asarray(contact_s_mm, dtype=float)
    points = np.column_stack([np.interp(s, grid, xy[:, 0]), np.interp(s, grid, xy[:, 1])])
    angle = np.interp(s, grid, theta)
    side = np.sign(np.interp(s, grid, kappa))
    side[side == 0] = 1.0
    normals = side[:, None] * np.column_stack([-np.sin(angle), np.cos(angle)])
    contacts = [{"s_mm": float(si), "x_mm": float(p[0]), "y_mm": float(p[1]),
                 "nx": float(n[0]), "ny": float(n[1])}
                for si, p, n in zip(s, points, normals, strict=True)]
    result = solve_case({**material, "contacts": contacts})
    touch = result["contact_forces"]
    forces = np.array([[c["fx_N"], c["fy_N"]] for c in touch])
    # where the equilibrium pulls, the wire rests on the opposite wall: same line, flipped normal
    normals *= np.sign(np.einsum("ij,ij->i", forces, normals))[:, None]
    return Scene(material, np.array([c["s_mm"] for c in touch]), forces,
                 np.array([[c["x_mm"], c["y_mm"]] for c in touch]), normals,
                 np.array(result["shape"]))


def normal_load_scene(
    contacts: tuple[tuple[float, float, float], ...],
    profile: str = "zipwire-stiff-035",
    length_mm: float = 250.0,
    elements: int = 400,
    tol_rad: float = 1e-10,
) -> Scene:
    """A forward solve whose point loads are kept normal to the deformed wire (damped fixed
    point on their directions): exactly what frictionless walls touching the wire there apply.

    contacts: (s_mm from the base, side +1 = force to the wire's left, magnitude N).
    """
    material: dict[str, Any] = {"length_mm": length_mm, **get_profile(profile).case_fields()}
    s = np.array([c[0] for c in contacts], dtype=float)
    side = np.array([c[1] for c in contacts], dtype=float)
    magnitude = np.array([c[2] for c in contacts], dtype=float)
    angle = side * np.pi / 2
    result: dict[str, Any] | None = None
    for _ in range(300):
        loads = [{"s_mm": float(a), "fx_N": float(f * np.cos(b)), "fy_N": float(f * np.sin(b))}
                 for a, f, b in zip(s, magnitude, angle, strict=True)]
        case = {**material, "elements": elements, "loads": loads}
        if result is not None:
            case["initial"] = result
        result = solve_case(case)
        shape = np.array(result["shape"])
        target = np.interp(s, shape[:, 0], shape[:, 3]) + side * np.pi / 2
        change = float(np.abs(target - angle).max())
        angle = 0.5 * (angle + target)
        if change < tol_rad:
            break
    else:
        raise ValueError("normal load scene: load directions did not settle")
    normals = np.column_stack([np.cos(angle), np.sin(angle)])
    xy = np.column_stack([np.interp(s, shape[:, 0], shape[:, 1]),
                          np.interp(s, shape[:, 0], shape[:, 2])])
    return Scene(material, s, magnitude[:, None] * normals, xy, normals, shape)


# contact sets (s, side, N) whose normal-load scenes deflect the tip 20-80 mm; the last two
# have contacts only 5 mm apart (a hard case for discretisation, ill-conditioned for images)
NORMAL_LOAD_SPECS = (
    ((85.0, 1.0, 0.029), (130.0, 1.0, 0.03), (175.0, -1.0, 0.017)),
    ((110.0, 1.0, 0.014), (115.0, -1.0, 0.068), (175.0, 1.0, 0.022)),
    ((110.0, -1.0, 0.078), (140.0, -1.0, 0.042), (155.0, 1.0, 0.069), (160.0, 1.0, 0.014)),
)

# contact sets at least 30 mm apart (as in a vessel), tips deflected 26-67 mm: image scenes
SEPARATED_SPECS = (
    ((60.0, -1.0, 0.096), (115.0, -1.0, 0.05), (145.0, 1.0, 0.04)),
    ((60.0, 1.0, 0.031), (150.0, -1.0, 0.081), (185.0, 1.0, 0.099), (220.0, -1.0, 0.032)),
    ((65.0, 1.0, 0.081), (140.0, -1.0, 0.087), (200.0, 1.0, 0.031)),
    ((80.0, 1.0, 0.041), (110.0, -1.0, 0.096), (205.0, 1.0, 0.022)),
)

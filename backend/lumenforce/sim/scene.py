"""Synthetic camera scenes with known contact forces: a wire shaped by the forward solver
inside a vessel drawn around it, for end-to-end tests of segmentation, model preparation and
the force estimate (and as a still frame for the digital twin).

Coordinates: image pixels (x right, y down) and the image's mm frame = pixels * mm_per_px.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.fem.frame import BaseFrame
from .load_scenes import SEPARATED_SPECS, normal_load_scene


@dataclass(frozen=True)
class ImageScene:
    """wire_px: (n, 2) the whole visible wire, from the image edge through the base to the tip
    (px). walls_px: the two vessel walls (px). base_px: where the modelled window starts.
    truth: the modelled wire's contacts, [s_mm, x_mm, y_mm, fx_N, fy_N] per row in the image's
    mm frame (forces of the wall on the wire); shape_mm: [s, x, y] of the modelled wire."""

    wire_px: np.ndarray
    walls_px: tuple[np.ndarray, np.ndarray]
    base_px: np.ndarray
    mm_per_px: float
    material: dict[str, Any]
    truth: np.ndarray
    shape_mm: np.ndarray
    size_px: tuple[int, int]


def _normals(points: np.ndarray) -> np.ndarray:
    tangent = np.gradient(points, axis=0)
    tangent /= np.hypot(*tangent.T)[:, None]
    return np.column_stack([-tangent[:, 1], tangent[:, 0]])


def image_scene(
    spec: tuple[tuple[float, float, float], ...] = SEPARATED_SPECS[0],
    mm_per_px: float = 0.2,
    size_px: tuple[int, int] = (1080, 1920),
    base_angle_rad: float = -0.15,
    wire_width_px: float = 4.0,
    clearance_mm: float = 3.0,
    bump_mm: float = 10.0,
    margin_px: float = 120.0,
) -> ImageScene:
    """The normal-load scene `spec` placed in an image, with vessel walls that touch the wire
    exactly at its contacts (on the side each wall pushes from) and stand clearance_mm off
    elsewhere; the vessel runs on beyond the tip and, with the wire, out of the image behind
    the base."""
    scene = normal_load_scene(spec)
    s_fine = np.arange(0.0, scene.shape[-1, 0] + 1e-9, 0.05)
    local = np.column_stack([np.interp(s_fine, scene.shape[:, 0], scene.shape[:, 1]),
                             np.interp(s_fine, scene.shape[:, 0], scene.shape[:, 2])])
    # place it: rotate by the base angle, then shift so it sits inside the image with a margin
    frame0 = BaseFrame((0.0, 0.0), base_angle_rad)
    placed = np.array([frame0.point_to_world(x, y) for x, y in local]) / mm_per_px
    height, width = size_px
    low, high = placed.min(axis=0), placed.max(axis=0)
    shift = np.array([margin_px, 0.5 * height]) - np.array([low[0], 0.5 * (low[1] + high[1])])
    if high[0] + shift[0] > width - margin_px or high[1] - low[1] > height - 2 * margin_px:
        raise ValueError("image scene: the wire does not fit the image at this mm_per_px")
    wire_model_px = placed + shift
    base_px = wire_model_px[0]
    frame = BaseFrame(tuple(base_px * mm_per_px), base_angle_rad)

    # proximal wire: straight back along the base tangent to the image edge
    back = -np.array([np.cos(base_angle_rad), np.sin(base_angle_rad)])
    reach = base_px[0] / max(-back[0], 1e-9) if back[0] < 0 else width
    proximal = base_px[None, :] + back[None, :] * np.linspace(reach + 20, 0, 200)[:, None]
    # distal vessel: straight on beyond the tip
    tip_dir = wire_model_px[-1] - wire_model_px[-40]
    tip_dir /= np.hypot(*tip_dir)
    distal = wire_model_px[-1] + tip_dir * np.linspace(0, 40.0 / mm_per_px, 80)[1:, None]
    axis_px = np.vstack([proximal[:-1], wire_model_px, distal])
    s_axis = np.concatenate([-(np.hypot(*np.diff(proximal, axis=0).T)[::-1].cumsum()[::-1]) *
                             mm_per_px, s_fine,
                             s_fine[-1] + np.hypot(*np.diff(np.vstack([wire_model_px[-1:],
                                                                        distal]), axis=0).T)
                             .cumsum() * mm_per_px])
    normals = _normals(axis_px)

    radius_mm = 0.5 * wire_width_px * mm_per_px
    truth = []
    walls = []
    contact_normals_world = np.array([frame0.vector_to_world(*n) for n in scene.normals])
    wire_normal_at = np.array([_normals(wire_model_px)[np.argmin(np.abs(s_fine - s))]
                               for s in scene.s_mm])
    # the wall a contact presses against lies opposite its force: side -sign(n . nu)
    sides = -np.sign(np.einsum("ij,ij->i", contact_normals_world, wire_normal_at))
    for side in (1.0, -1.0):
        gap = np.full_like(s_axis, clearance_mm)
        for s_c, sd in zip(scene.s_mm, sides, strict=True):
            if sd == side:
                gap = np.minimum(gap, clearance_mm * (1 - np.exp(-((s_axis - s_c) / bump_mm)**2)))
        walls.append(axis_px + side * normals * ((radius_mm + gap) / mm_per_px)[:, None])
    for s_c, p, f in zip(scene.s_mm, scene.contact_xy_mm, scene.forces_N, strict=True):
        x, y = frame.point_to_world(*p)
        fx, fy = frame.vector_to_world(*f)
        truth.append([s_c, x, y, fx, fy])
    shape_mm = np.column_stack([s_fine, wire_model_px * mm_per_px])
    wire_px = np.vstack([proximal[:-1], wire_model_px])
    return ImageScene(wire_px, (walls[0], walls[1]), base_px, mm_per_px, scene.material,
                      np.array(truth), shape_mm, size_px)

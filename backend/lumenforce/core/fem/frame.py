"""The wire's base frame: the solver works with the base at the origin and its tangent along +x
(Algorithm 2); measurements live in the image's mm frame. These map cases and results between
the two, so that the inverse problem is the same for any rigid placement of the data."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .solve import BeamResult


@dataclass(frozen=True)
class BaseFrame:
    """Base point (mm, world frame) and base tangent angle (rad, world frame)."""

    origin_mm: tuple[float, float]
    angle_rad: float

    def _rot(self) -> tuple[float, float]:
        return math.cos(self.angle_rad), math.sin(self.angle_rad)

    def point_to_local(self, x: float, y: float) -> tuple[float, float]:
        c, s = self._rot()
        dx, dy = x - self.origin_mm[0], y - self.origin_mm[1]
        return c * dx + s * dy, -s * dx + c * dy

    def vector_to_local(self, vx: float, vy: float) -> tuple[float, float]:
        c, s = self._rot()
        return c * vx + s * vy, -s * vx + c * vy

    def point_to_world(self, x: float, y: float) -> tuple[float, float]:
        c, s = self._rot()
        return self.origin_mm[0] + c * x - s * y, self.origin_mm[1] + s * x + c * y

    def vector_to_world(self, vx: float, vy: float) -> tuple[float, float]:
        c, s = self._rot()
        return c * vx - s * vy, s * vx + c * vy

    def points_to_local(self, xy_mm: np.ndarray) -> np.ndarray:
        """point_to_local of each row of a (k, 2) array."""
        d = np.asarray(xy_mm, dtype=float).reshape(-1, 2) - np.asarray(self.origin_mm)
        return self.vectors_to_local(d)

    def vectors_to_local(self, v: np.ndarray) -> np.ndarray:
        """vector_to_local of each row of a (k, 2) array."""
        c, s = self._rot()
        v = np.asarray(v, dtype=float).reshape(-1, 2)
        return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]])

    def points_to_world(self, xy_mm: np.ndarray) -> np.ndarray:
        """point_to_world of each row of a (k, 2) array."""
        c, s = self._rot()
        p = np.asarray(xy_mm, dtype=float).reshape(-1, 2)
        return np.column_stack([self.origin_mm[0] + c * p[:, 0] - s * p[:, 1],
                                self.origin_mm[1] + s * p[:, 0] + c * p[:, 1]])

    def vectors_to_world(self, v: np.ndarray) -> np.ndarray:
        """vector_to_world of each row of a (k, 2) array."""
        c, s = self._rot()
        v = np.asarray(v, dtype=float).reshape(-1, 2)
        return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]])

    def shape_to_world(self, shape: np.ndarray) -> np.ndarray:
        """A shape (n, 4) [s, x, y, phi] in the base frame -> world (the angles turned too)."""
        shape = np.asarray(shape, dtype=float)
        world = np.empty_like(shape)
        world[:, 0] = shape[:, 0]
        world[:, 1:3] = self.points_to_world(shape[:, 1:3])
        world[:, 3] = shape[:, 3] + self.angle_rad
        return world


def case_to_local(case: dict[str, Any], frame: BaseFrame) -> dict[str, Any]:
    """A case whose loads, pinned points and contacts are in world coordinates -> base frame."""
    out = dict(case)
    if case.get("loads"):
        out["loads"] = [{**ld, **dict(zip(("fx_N", "fy_N"),
                                          frame.vector_to_local(ld["fx_N"], ld["fy_N"]),
                                          strict=True))} for ld in case["loads"]]
    if case.get("prescribed"):
        out["prescribed"] = [{**p, **dict(zip(("x_mm", "y_mm"),
                                              frame.point_to_local(p["x_mm"], p["y_mm"]),
                                              strict=True))} for p in case["prescribed"]]
    if case.get("contacts"):
        out["contacts"] = [{**c, **dict(zip(("x_mm", "y_mm"),
                                            frame.point_to_local(c["x_mm"], c["y_mm"]),
                                            strict=True)),
                            **dict(zip(("nx", "ny"), frame.vector_to_local(c["nx"], c["ny"]),
                                       strict=True))} for c in case["contacts"]]
    return out


def result_to_world(result: dict[str, Any], frame: BaseFrame) -> dict[str, Any]:
    """A solver result (base frame) -> world coordinates; magnitudes are unchanged."""
    out = dict(result)

    def force(item: dict[str, Any]) -> dict[str, Any]:
        fx, fy = frame.vector_to_world(item["fx_N"], item["fy_N"])
        moved = {**item, "fx_N": fx, "fy_N": fy}
        if "x_mm" in item:
            moved["x_mm"], moved["y_mm"] = frame.point_to_world(item["x_mm"], item["y_mm"])
        return moved

    out["reactions"] = [force(r) for r in result["reactions"]]
    out["contact_forces"] = [force(c) for c in result["contact_forces"]]
    out["base_reaction"] = force(result["base_reaction"])
    out["shape"] = frame.shape_to_world(result["shape"]).tolist()
    return out


def beam_result_to_world(result: BeamResult, frame: BaseFrame) -> BeamResult:
    """A typed solver result (base frame) -> world coordinates (result_to_world's arrays)."""
    return replace(result, contact_xy_mm=frame.points_to_world(result.contact_xy_mm),
                   contact_f_N=frame.vectors_to_world(result.contact_f_N),
                   reaction_f_N=frame.vectors_to_world(result.reaction_f_N),
                   base_f_N=frame.vectors_to_world(result.base_f_N)[0],
                   shape=frame.shape_to_world(result.shape))

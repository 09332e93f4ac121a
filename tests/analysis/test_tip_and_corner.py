"""Image to force where the largest forces are: a tip pressed end-on into a wall, and a wire
pressed over a convex wall corner (the lip of an ostium). Each scene is drawn around a forward
solution of the independent continuum solver, so its wall forces are known; the frames are
rendered with blur and noise and analysed as a recorded trial is."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lumenforce.analysis.pipeline import FrameAnalyzer
from lumenforce.core.calibration import Calibration
from lumenforce.core.continuum import solve_continuum
from lumenforce.core.segmentation.types import SegmentationParams
from lumenforce.sim.render import RenderStyle, render_frame, render_roadmap

MM_PER_PX = 0.2
WIRE_PX = 4.0
RADIUS_MM = 0.5 * WIRE_PX * MM_PER_PX
LENGTH_MM = 60.0
MATERIAL = {"length_mm": LENGTH_MM, "ei_profile": [[0.0, 40.0], [20.0, 300.0]],
            "ea_N": 2.0e4, "kga_N": 8.0e3}
ORIGIN_PX = np.array([120.0, 300.0])  # the base (the analysis window starts here)
SIZE_PX = (560, 520)


def _solve(loads: list[dict[str, float]]) -> np.ndarray:
    return np.asarray(solve_continuum({**MATERIAL, "loads": loads})["shape"])


def _at(shape: np.ndarray, s_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit tangent of a shape [s, x, y, theta] at s_mm."""
    theta = float(np.interp(s_mm, shape[:, 0], shape[:, 3]))
    point = np.array([np.interp(s_mm, shape[:, 0], shape[:, c]) for c in (1, 2)])
    return point, np.array([math.cos(theta), math.sin(theta)])


def _normal_load(s_mm: float, force_N: float, sign: float, extra: list[dict[str, float]]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The shape with a load of force_N at s_mm kept normal to the deformed wire (a
    frictionless contact: the dead load's direction iterated), and that load's direction."""
    direction = np.array([0.0, sign])
    grid = np.linspace(0.0, LENGTH_MM, 61)
    shape = (_solve(extra) if extra else
             np.column_stack([grid, grid, np.zeros_like(grid), np.zeros_like(grid)]))
    for _ in range(10):
        _, tangent = _at(shape, s_mm)
        direction = sign * np.array([-tangent[1], tangent[0]])
        load = {"s_mm": s_mm, "fx_N": float(force_N * direction[0]),
                "fy_N": float(force_N * direction[1])}
        shape = _solve([load, *extra])
    return shape, direction


def _px(points_mm: np.ndarray) -> np.ndarray:
    """Base-frame mm -> image px (y down: the base frame's y is flipped)."""
    p = np.atleast_2d(points_mm) / MM_PER_PX
    return np.column_stack([ORIGIN_PX[0] + p[:, 0], ORIGIN_PX[1] - p[:, 1]])


def _offset(shape: np.ndarray, side: float, gap_mm: np.ndarray) -> np.ndarray:
    """The wire's centreline offset by radius + gap to one side (+1: left of the wire)."""
    theta = shape[:, 3]
    normal = np.column_stack([-np.sin(theta), np.cos(theta)])
    return shape[:, 1:3] + side * (RADIUS_MM + gap_mm)[:, None] * normal


def _analyse(wire_mm: np.ndarray, walls_mm: list[np.ndarray], frames: int = 3) -> list:
    """Noisy frames against a noise-free roadmap (an average of empty-vessel frames): one
    noisy roadmap tilts the wall normals by ~0.5 degree, which an end-on contact, mostly
    axial, turns into a 20 % force bias (measured; README, Accuracy)."""
    style = RenderStyle(size_px=SIZE_PX, wire_width_px=WIRE_PX)
    clean = RenderStyle(size_px=SIZE_PX, wire_width_px=WIRE_PX, noise_sigma=0.0)
    rng = np.random.default_rng(7)
    proximal = np.array([[-ORIGIN_PX[0] * MM_PER_PX - 5.0, 0.0], [0.0, 0.0]])
    wire_px = _px(np.vstack([proximal, wire_mm]))
    walls_px = [_px(w) for w in walls_mm]
    analyzer = FrameAnalyzer(render_roadmap(walls_px, clean, None),
                             Calibration.from_scale(MM_PER_PX), ORIGIN_PX,
                             {k: v for k, v in MATERIAL.items() if k != "length_mm"},
                             SegmentationParams())
    images = [render_frame(wire_px, walls_px, style, rng) for _ in range(frames)]
    for image in images:  # the analysis only reads its frame (live: the shared buffer)
        image.setflags(write=False)
    results = [analyzer.analyze(image, k, k / 30.0) for k, image in enumerate(images)]
    assert all(r.status == "ok" for r in results), [(r.status, r.message) for r in results]
    for r in results:  # the stress along the wire, per FEM node, from the solver's moments
        assert r.stress_MPa is not None and len(r.stress_MPa) == len(r.shape_mm)
        np.testing.assert_array_equal(r.stress_MPa[:, 0], r.shape_mm[:, 0])
        assert r.stress_MPa[:, 1].max() == r.max_stress_MPa > 0.0
    return results


def _nearest(result, point_mm: np.ndarray) -> dict:
    """The estimated contact nearest a base-frame point (contacts are in image mm)."""
    target = _px(point_mm)[0] * MM_PER_PX
    return min(result.contacts, key=lambda c: math.dist((c["x_mm"], c["y_mm"]), target))


def _image_normal(v: np.ndarray) -> np.ndarray:
    return np.array([v[0], -v[1]])  # base frame -> image mm (y flipped)


def end_on_scene(wall_angle_deg: float, tip_fn: float, side_fn: float, side_s: float
                 ) -> tuple[np.ndarray, list[np.ndarray], np.ndarray, np.ndarray]:
    """A tip pressed into a wall whose normal is wall_angle_deg off the unloaded axis, with a
    second contact at side_s on a side wall: the shape, the walls (base frame mm), the end
    wall's normal and the angle (deg) between the end's axis and that normal."""
    normal = np.array([-math.cos(math.radians(wall_angle_deg)),
                       math.sin(math.radians(wall_angle_deg))])
    tip_load = {"s_mm": LENGTH_MM, "fx_N": float(tip_fn * normal[0]),
                "fy_N": float(tip_fn * normal[1])}
    shape, side_dir = _normal_load(side_s, side_fn, -1.0, [tip_load])
    end, axis = _at(shape, LENGTH_MM)
    # the end wall: through the cap's touching point, across the wire
    touch = end - RADIUS_MM * normal
    along = np.array([-normal[1], normal[0]])
    s = shape[:, 0]
    side_gap = 3.0 * (1.0 - np.exp(-((s - side_s) / 8.0) ** 2))
    pushed_from = -1.0 if (side_dir @ np.array([-axis[1], axis[0]])) > 0 else 1.0
    walls = []
    for side, gap in ((pushed_from, side_gap), (-pushed_from, np.full_like(s, 3.0))):
        wall = _offset(shape, side, gap)
        wall = np.vstack([wall[:1] - [30.0, 0.0], wall])
        wall = wall[(wall - touch) @ normal > 0.0]
        # where the side wall meets the end wall: step along the end wall to it
        t = float((wall[-1] - touch) @ along)
        walls.append(np.vstack([wall, touch + t * along]))
    # one polygon: side wall 0, along the end wall, back along side wall 1
    walls[0] = np.vstack([walls[0], walls[1][-1:]])
    return shape, walls, normal, math.degrees(math.acos(-axis @ normal))


def test_a_tip_pressed_end_on_into_a_wall():
    """The tip meets a wall whose normal is 20 degrees off the wire's axis, with a second
    contact 12 mm behind it on the side wall (the typical pair of the largest forces)."""
    tip_fn, side_fn, side_s = 0.06, 0.02, 48.0
    shape, walls, normal, angle_deg = end_on_scene(20.0, tip_fn, side_fn, side_s)
    assert 10.0 < angle_deg < 40.0  # end-on
    end = shape[-1, 1:3]
    results = _analyse(shape[:, 1:3], walls, frames=5)
    tips, sides = [], []
    for r in results:
        # the end touches: the contact is the centreline's last sample, held at the end
        seen = r.segmentation.contacts
        assert seen[-1].at_tip and seen[-1].index == len(r.segmentation.centerline.s_px) - 1
        tip = _nearest(r, end)
        assert math.dist((tip["x_mm"], tip["y_mm"]), _px(end)[0] * MM_PER_PX) < 1.0
        assert tip["s_mm"] == pytest.approx(r.length_mm, abs=1e-6)
        tips.append(tip["fn_N"])
        sides.append(_nearest(r, _at(shape, side_s)[0])["fn_N"])
    # a force 30 degrees off the wire's end is mostly axial: the frame-to-frame spread under
    # camera noise is ~10 % (the physics of it), so the median over the frames is checked
    assert np.median(tips) == pytest.approx(tip_fn, rel=0.15), tips
    assert np.median(sides) == pytest.approx(side_fn, rel=0.30), sides
    # the split is at the wall's normal: the end-on force is almost all normal
    tip = _nearest(results[0], end)
    f = np.array([tip["fx_N"], tip["fy_N"]])
    assert f @ _image_normal(normal) == pytest.approx(tip["fn_N"], rel=1e-6, abs=1e-9)


def test_a_wire_pressed_over_a_convex_wall_corner():
    """The wire bends over the lip of an ostium: the wall turns away 25 degrees behind the
    touching point and 55 degrees ahead of it. A fit across the corner tilts the normal; the
    force is normal to the wire where it touches the corner."""
    corner_s, force_N = 35.0, 0.04
    shape, direction = _normal_load(corner_s, force_N, 1.0, [])
    point, tangent = _at(shape, corner_s)
    vertex = point - RADIUS_MM * direction
    away = -direction  # from the wire towards the wall side

    def branch(angle_deg: float, forward: float) -> np.ndarray:
        a = math.radians(angle_deg)
        d = forward * tangent * math.cos(a) + away * math.sin(a)
        return vertex + np.linspace(0.0, 80.0, 161)[:, None] * d

    behind, ahead = branch(25.0, -1.0)[::-1], branch(55.0, 1.0)[1:]
    lower = np.vstack([behind[:1] - [40.0, 0.0], behind, ahead])
    top = float(shape[:, 2].max()) + 4.0
    upper = np.array([[lower[0, 0], top], [lower[:, 0].max() + 40.0, top]])
    if float((upper[0] - vertex) @ direction) < 0:  # the upper wall on the lumen side
        raise AssertionError("scene: the walls are on the wrong sides")
    results = _analyse(shape[:, 1:3], [lower, upper])
    for r in results:
        contact = _nearest(r, point)
        assert math.dist((contact["x_mm"], contact["y_mm"]), _px(point)[0] * MM_PER_PX) < 1.0
        assert contact["fn_N"] == pytest.approx(force_N, rel=0.08), contact
        # the force's direction: normal to the wire there (within 5 degrees)
        f = np.array([contact["fx_N"], contact["fy_N"]])
        n = _image_normal(direction)
        assert math.degrees(math.acos(f @ n / np.hypot(*f))) < 5.0

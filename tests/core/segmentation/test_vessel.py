"""Vessel boundary of rendered roadmaps against the walls they were drawn from."""

import dataclasses

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from lumenforce.core.segmentation import vessel_boundary
from lumenforce.sim.render import densify, render_frame

from .conftest import PARAMS
from .scenes import STYLE, distances_to, vessel_scene


def outline(walls):
    """The lumen polygon's outline (wall0, its far closing segment, wall1)."""
    return np.vstack([walls[0], walls[1][::-1]])


def true_lumen_normals(points, walls, path):
    """Unit normals of the nearest wall at points (n, 2), pointing to the vessel's path."""
    dense = [densify(w, 0.25) for w in walls]
    best = np.full(len(points), np.inf)
    normals = np.zeros_like(points)
    for w in dense:
        d, i = cKDTree(w).query(points)
        t = np.gradient(w, axis=0)[i]
        n = np.stack([-t[:, 1], t[:, 0]], axis=1) / np.hypot(*t.T)[:, None]
        closer = d < best
        best[closer], normals[closer] = d[closer], n[closer]
    to_path = cKDTree(path).query(points)[1]
    flip = np.einsum("ij,ij->i", path[to_path] - points, normals) < 0
    normals[flip] *= -1
    return normals, best


def test_edge_points_lie_on_the_walls_subpixel(rendered):
    for r in rendered[:3]:
        d = distances_to(r.boundary.points_px, outline(r.scene.walls))
        assert np.median(d) < 0.15
        assert np.mean(d < 0.5) > 0.98


def test_lumen_side_points_into_the_lumen(rendered):
    r = rendered[0]
    pts = r.boundary.points_px
    normals, d = true_lumen_normals(pts, r.scene.walls, r.scene.path)
    side = d < 1.0  # side walls, not the vessel's far end
    cos = np.einsum("ij,ij->i", r.boundary.lumen_side[side], normals[side])
    angles = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    assert np.median(angles) < 3.0
    assert np.percentile(angles, 99) < 15.0


def test_lumen_side_of_a_dark_lumen():
    scene = vessel_scene(11, 500.0, 3)
    style = dataclasses.replace(STYLE, lumen_gray=40.0)
    roadmap = scene.frame(np.random.default_rng(5), style, wire=False)
    b = vessel_boundary(roadmap, PARAMS)
    normals, d = true_lumen_normals(b.points_px, scene.walls, scene.path)
    side = d < 1.0
    assert np.mean(np.einsum("ij,ij->i", b.lumen_side[side], normals[side]) > 0.9) > 0.99


def test_distance_and_nearest_match_a_brute_force_search(rendered):
    b = rendered[1].boundary
    ys, xs = np.nonzero(b.edges)
    rng = np.random.default_rng(0)
    q = np.stack([rng.integers(0, b.shape[1], 3000), rng.integers(0, b.shape[0], 3000)], 1)
    around = b.points_px[::20]
    q = np.vstack([q, np.round(around + rng.uniform(-12, 12, around.shape)).astype(int)])
    q = q[(q[:, 0] >= 0) & (q[:, 0] < b.shape[1]) & (q[:, 1] >= 0) & (q[:, 1] < b.shape[0])]
    exact, _ = cKDTree(np.stack([xs, ys], axis=1)).query(q)
    approx = b.distance_px[q[:, 1], q[:, 0]]
    assert np.allclose(approx, exact, rtol=0.03, atol=0.1)
    labelled = np.hypot(*(b.points_px[b.nearest[q[:, 1], q[:, 0]]] - q).T)
    close = exact < 15.0  # where contacts are looked for
    assert close.sum() > 50
    assert np.all(labelled[close] <= exact[close] + 1.0)


def test_edges_under_a_wire_mask_are_dropped():
    scene = vessel_scene(12, 500.0, 2)
    rng = np.random.default_rng(6)
    roadmap = render_frame(scene.wire, scene.walls, STYLE, rng)  # a roadmap showing the wire
    mask = np.zeros(roadmap.shape, np.uint8)
    pts = np.round(densify(scene.wire, 0.5)).astype(int)
    pts = pts[(pts[:, 0] >= 0) & (pts[:, 0] < roadmap.shape[1])]
    mask[pts[:, 1], pts[:, 0]] = 255
    mask = cv2.dilate(mask, np.ones((5, 5), np.uint8))
    plain = vessel_boundary(roadmap, PARAMS)
    masked = vessel_boundary(roadmap, PARAMS, wire_mask=mask)
    def near(b):  # the wire's own edges: beside it, off the walls
        return ((distances_to(b.points_px, scene.wire) < 3.5)
                & (distances_to(b.points_px, outline(scene.walls)) > 1.0))

    assert near(plain).sum() > 200  # the wire's own edges
    assert near(masked).sum() == 0
    lumen = scene.at([scene.s_base + 100.0])[0].round().astype(int)
    assert masked.roadmap_blurred[lumen[1], lumen[0]] > 140  # inpainted to the lumen's gray


def test_explicit_high_threshold_and_no_edges():
    roadmap = np.full((120, 160), 100, np.uint8)
    b = vessel_boundary(roadmap, dataclasses.replace(PARAMS, canny_high=50.0))
    assert len(b.points_px) == 0 and b.lumen_side is None
    assert np.isinf(b.distance_px).all()


@pytest.mark.parametrize("x_wall", [60.25, 60.5, 60.8])
def test_straight_wall_is_found_subpixel(x_wall):
    walls = [np.array([[x_wall, -50.0], [x_wall, 200.0]]),
             np.array([[110.0, -50.0], [110.0, 200.0]])]
    style = dataclasses.replace(STYLE, size_px=(120, 160), noise_sigma=0.0, illumination=0.0)
    b = vessel_boundary(render_frame(None, walls, style, None), PARAMS)
    left = b.points_px[b.points_px[:, 0] < 85]
    left = left[(left[:, 1] > 5) & (left[:, 1] < 115)]
    assert np.allclose(left[:, 0], x_wall, atol=0.05)
    assert np.allclose(b.lumen_side[b.points_px[:, 0] < 85][5:-5], [1.0, 0.0], atol=1e-3)


def test_edge_polylines_trace_each_edge_once():
    """Two one-pixel walls (a line and an arc) come back as polylines over their pixels, each
    drawn once (a thin edge's contour goes out and back), specks left out."""
    import cv2

    from lumenforce.core.segmentation.vessel import edge_polylines_px

    edges = np.zeros((120, 200), np.uint8)
    cv2.line(edges, (10, 20), (190, 30), 255, 1)
    cv2.ellipse(edges, (100, 90), (60, 25), 0, 200, 340, 255, 1)
    edges[5, 5] = 255  # a speck
    lines = edge_polylines_px(edges, tolerance_px=0.5)
    assert lines and all(line.shape[1] == 2 for line in lines)
    ys, xs = np.nonzero(edges)
    pixels = np.column_stack([xs, ys]).astype(float)
    # every polyline vertex is an edge pixel, and every wall pixel is within 1 px of a segment
    for line in lines:
        assert np.min(np.hypot(*(pixels[None] - line[:, None]).transpose(2, 0, 1)), axis=1
                      ).max() < 1e-9
    dense = np.vstack([np.linspace(a, b, int(np.hypot(*(b - a)) * 4) + 2)
                       for line in lines for a, b in zip(line[:-1], line[1:], strict=True)])
    wall = pixels[np.hypot(pixels[:, 0] - 5, pixels[:, 1] - 5) > 0]
    near = np.hypot(*(wall[:, None] - dense[None]).transpose(2, 0, 1)).min(axis=1)
    assert near.max() <= 1.0
    # drawn once: the polylines are about as long as the walls, not twice as long
    length = sum(np.hypot(*np.diff(line, axis=0).T).sum() for line in lines)
    wall_length = np.hypot(180, 10) + 0.5 * np.pi * (60 + 25) * 140 / 180  # about
    assert 0.85 * wall_length < length < 1.3 * wall_length

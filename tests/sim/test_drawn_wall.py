"""The twin's drawn walls are the physics' walls: the lumen edge of the camera image and the wall
polylines the twin reports lie where the simulator's smoothed distance field stops the wire,
also at the ostium corners that the smoothing rounds (where the phantom's sharp outline lies
~1 px away): a wire the physics presses against the wall is drawn touching it."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from lumenforce.core.profiles import get_profile
from lumenforce.sim.camera_view import PhantomCamera
from lumenforce.sim.distance_grid import phantom_grid, smooth_wall_polylines_mm, wire_wall
from lumenforce.sim.phantom import wall_polylines_mm
from lumenforce.sim.phantom_library import get_phantom
from lumenforce.sim.render import RenderStyle

MM = 0.2  # mm per px, the twin's default
WINDOW_MM = (150.0, 40.0)  # top-left of a window over the arch's branch ostia
SIZE = (450, 500)  # px
SHARP = RenderStyle(size_px=SIZE, noise_sigma=0.0, illumination=0.0, blur_sigma_px=0.0)
RADIUS_MM = 0.5 * get_profile("stiff-035").case_fields()["diameter_mm"]  # the twin's wire


@pytest.fixture(scope="module")
def arch():
    return get_phantom("aortic-arch")


@pytest.fixture(scope="module")
def corner(arch):
    """The sharp outline's ostium corner (a run end) farthest from the physics' wall."""
    ends = np.vstack([r[[0, -1]] for r in wall_polylines_mm(arch)])
    sd, _, _ = phantom_grid(arch).query(ends)
    return ends[np.argmax(np.abs(sd))], float(np.abs(sd).max())


def drawn_edge_px(image: np.ndarray, level: float) -> np.ndarray:
    """(k, 2) [x, y] px where the image crosses level between horizontally or vertically
    adjacent pixel centres (linear interpolation): the drawn lumen edge."""
    g = image.astype(float) - level
    points = []
    for axis in (0, 1):
        a = g[:-1, :] if axis == 0 else g[:, :-1]
        b = g[1:, :] if axis == 0 else g[:, 1:]
        rows, cols = np.nonzero((a < 0) != (b < 0))
        t = a[rows, cols] / (a[rows, cols] - b[rows, cols])
        points.append(np.column_stack([cols + t * (axis == 1), rows + t * (axis == 0)]))
    return np.vstack(points)


def drawn_edge_mm(arch, wire_radius_mm: float) -> np.ndarray:
    """The lumen edge (k, 2) mm of the camera's roadmap over the window."""
    cam = PhantomCamera(arch, MM, SIZE, WINDOW_MM, SHARP, wire_radius_mm=wire_radius_mm)
    level = 0.5 * (SHARP.background_gray + SHARP.lumen_gray)
    return cam.px_to_mm(drawn_edge_px(cam.roadmap(None), level))


def touching_centres(arch, corner_mm: np.ndarray) -> np.ndarray:
    """Wire centres the physics has just touching the wall (sd = -radius) within 1 mm of the
    corner."""
    turns = np.linspace(0.0, 40 * np.pi, 4000)
    around = corner_mm + np.linspace(0.1, 2.0, 4000)[:, None] * np.column_stack(
        [np.cos(turns), np.sin(turns)])
    centres = phantom_grid(arch).to_level(around, -RADIUS_MM)
    return centres[np.hypot(*(centres - corner_mm).T) < 1.0]


def test_the_corner_is_where_sharp_and_smooth_walls_differ(corner):
    _, offset_mm = corner
    assert offset_mm > 0.7 * MM  # drawing the sharp outline would fail the tests below


def test_the_camera_draws_the_zero_level_set(arch, corner):
    edge_mm = drawn_edge_mm(arch, 0.0)
    sd_px = phantom_grid(arch).query(edge_mm)[0] / MM
    assert len(edge_mm) > 2000
    assert np.abs(sd_px).max() < 0.15  # the whole edge, every ostium in the window included
    near = np.hypot(*(edge_mm - corner[0]).T) < 1.0
    assert near.sum() >= 10
    assert np.abs(sd_px[near]).max() < 0.15


def test_a_wire_pressed_into_a_corner_is_drawn_touching_it(arch, corner):
    edge_mm = drawn_edge_mm(arch, RADIUS_MM)
    wall = wire_wall(arch, RADIUS_MM)
    assert np.abs(wall.distance(edge_mm)).max() < 0.15 * MM
    # the wall the wire meets stands a little into the lumen at rounded corners (the smoothed
    # field is no true distance there), never far from the field's zero level set
    assert np.abs(phantom_grid(arch).query(edge_mm)[0]).max() < 0.7 * MM
    centres = touching_centres(arch, corner[0])
    assert len(centres) > 100
    gap_px = (cKDTree(edge_mm).query(centres)[0] - RADIUS_MM) / MM
    assert gap_px.min() > -0.15 and gap_px.max() < 0.3  # the zero level set: up to 1.1 px
    assert np.median(np.abs(gap_px)) < 0.1


@pytest.mark.parametrize("radius_mm", [0.0, RADIUS_MM])
def test_reported_walls_are_the_drawn_walls(arch, corner, radius_mm):
    wall = wire_wall(arch, radius_mm)
    walls = smooth_wall_polylines_mm(arch, radius_mm)
    assert len(walls) == len(wall_polylines_mm(arch))  # the same runs, open at the ostia
    points = np.vstack(walls)
    assert np.abs(wall.distance(points)).max() < 1e-3
    if radius_mm == 0.0:
        assert np.abs(phantom_grid(arch).query(points)[0]).max() < 1e-3
    t = np.linspace(0.0, 1.0, 33)[:, None, None]
    chords = np.vstack([(w[:-1] + t * (w[1:] - w[:-1])).reshape(-1, 2) for w in walls])
    assert np.abs(wall.distance(chords)).max() < 0.01  # the segments follow rounded corners
    # the dashboard's wall is the drawn one: the camera's edge lies on the reported polylines
    gap_mm, _ = cKDTree(chords).query(drawn_edge_mm(arch, radius_mm))
    assert gap_mm.max() < 0.5 * MM
    assert cKDTree(points).query(corner[0])[0] > 0.5 * MM  # not the sharp corner

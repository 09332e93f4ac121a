"""The phantom camera against known geometry: sub-pixel wire centre and width, the lumen edge
on the phantom's wall, agreement with the reference renderer, noise, sizes and the bench."""

import numpy as np
import pytest

from lumenforce.bench.sim import run_sim_bench
from lumenforce.sim.camera_view import PhantomCamera
from lumenforce.sim.phantom import Phantom, Vessel, lumen_mask
from lumenforce.sim.phantom_library import get_phantom
from lumenforce.sim.render import RenderStyle, render_frame

CLEAN = RenderStyle(noise_sigma=0.0, illumination=0.0)
MM = 0.2  # mm per px
SIZE = (540, 960)


def tube(slope: float = 0.0, y_mm: float = 54.0, radius_mm: float = 30.0) -> Phantom:
    """One straight vessel across the image, centerline y = y_mm + slope * (x - 96) (mm)."""
    x = np.arange(-20.0, 212.0, 0.5)
    centre = np.column_stack([x, y_mm + slope * (x - 96.0)])
    v = Vessel("tube", centre, np.full(len(x), radius_mm))
    return Phantom("tube", (v,), "tube", centre[40], np.array([1.0, 0.0]))


@pytest.fixture(scope="module")
def camera():
    return PhantomCamera(tube(), MM, SIZE, (0.0, 0.0), CLEAN)


def column_centroids(dip: np.ndarray, rows_true: np.ndarray, cols: np.ndarray, half: int = 12):
    """Contrast-weighted row centroid of a near-horizontal line in each column."""
    rows = np.arange(dip.shape[0])[:, None]
    w = dip[:, cols] * (np.abs(rows - rows_true[None, :]) <= half)
    return (w * rows).sum(axis=0) / w.sum(axis=0)


@pytest.mark.parametrize("y0", [270.0, 270.25, 270.5, 270.83])
@pytest.mark.parametrize("slope", [0.0, 0.17, 0.45])
def test_straight_wire_centre_is_subpixel(camera, y0, slope):
    xs = np.array([50.0, 900.0])
    wire_px = np.column_stack([xs, y0 + slope * (xs - 480.0)])
    frame = camera.frame(camera.px_to_mm(wire_px), None)
    dip = CLEAN.lumen_gray - frame.astype(float)
    cols = np.arange(300, 660)
    truth = y0 + slope * (cols - 480.0)
    err = (column_centroids(dip, truth, cols) - truth) / np.hypot(1.0, slope)  # along the normal
    assert np.abs(err).max() < 0.05
    assert abs(err.mean()) < 0.01


def test_curved_wire_centre_is_on_the_arc(camera):
    centre, radius = np.array([480.0, 420.3]), 150.37
    phi = np.linspace(-np.pi + 0.3, -0.3, 800)
    arc = centre + radius * np.column_stack([np.cos(phi), np.sin(phi)])
    dip = CLEAN.lumen_gray - camera.frame(camera.px_to_mm(arc), None).astype(float)
    cols = np.arange(450, 511)  # near the top, where the arc runs along the rows
    truth = centre[1] - np.sqrt(radius**2 - (cols - centre[0]) ** 2)
    err = column_centroids(dip, truth, cols) - truth
    assert np.abs(err).max() < 0.05


def test_wire_width_and_gray_levels(camera):
    wire_px = np.array([[50.0, 270.4], [900.0, 300.1]])
    img = camera.clean(camera.px_to_mm(wire_px))
    dip = CLEAN.lumen_gray - img[230:340, 300:660].astype(float)
    cos = 1.0 / np.hypot(1.0, 29.7 / 850.0)
    width = dip.sum(axis=0) * cos / (CLEAN.lumen_gray - CLEAN.wire_gray)
    assert width == pytest.approx(np.full(width.shape, CLEAN.wire_width_px), abs=0.01)
    assert img.dtype == np.float32 and img.shape == SIZE
    assert np.allclose(camera.clean(None), camera.static)


@pytest.mark.parametrize("offset_mm", [0.0, 0.037, 0.1, 0.163])
@pytest.mark.parametrize("slope", [0.0, 0.2])
def test_lumen_edge_is_on_the_phantom_wall(offset_mm, slope):
    cam = PhantomCamera(tube(slope, 54.0 + offset_mm, 20.0), MM, SIZE, (0.0, 0.0), CLEAN)
    img = cam.roadmap(None).astype(float)
    half = 0.5 * (CLEAN.background_gray + CLEAN.lumen_gray)
    for col in (300, 480, 700):
        centre = (54.0 + offset_mm + slope * (col * MM - 96.0)) / MM
        for wall in (centre - 20.0 / MM * np.hypot(1.0, slope), centre + 20.0 / MM
                     * np.hypot(1.0, slope)):
            i = int(np.floor(wall))
            g = img[i - 3:i + 5, col]
            j = int(np.argmax(np.diff(np.sign(g - half)) != 0))
            crossing = i - 3 + j + (half - g[j]) / (g[j + 1] - g[j])
            assert crossing == pytest.approx(wall, abs=0.1)


@pytest.mark.parametrize("vertices", [30, 300])
def test_agrees_with_the_reference_renderer(vertices):
    style = RenderStyle(size_px=SIZE, noise_sigma=0.0)
    cam = PhantomCamera(tube(), MM, SIZE, (0.0, 0.0), style)
    xs = np.linspace(-100.0, 1100.0, 200)
    walls = [np.column_stack([xs, np.full(200, 270.0 + s * 150.0)]) for s in (1, -1)]
    phase = np.linspace(0.0, 5.8, vertices)
    wire = np.column_stack([np.linspace(100.3, 800.6, vertices), 260.2 + 40 * np.sin(phase)])
    ref = render_frame(wire, walls, style, None).astype(int)  # exact coverage, then blur
    diff = np.abs(cam.frame(cam.px_to_mm(wire), None).astype(int) - ref)[:, 40:920]
    assert diff.max() <= 3  # gray levels, of a 145 wire contrast; wire ends included
    assert (diff > 2).mean() < 1e-4  # it blurs sampled coverage
    assert diff.mean() < 0.01


def test_noise_differs_per_frame_and_roadmap_has_no_wire():
    style = RenderStyle(size_px=SIZE, noise_sigma=5.0, illumination=0.1)
    cam = PhantomCamera(tube(), MM, SIZE, (0.0, 0.0), style)
    wire_mm = cam.px_to_mm(np.array([[100.0, 275.0], [800.0, 275.0]]))
    rng = np.random.default_rng(1)
    a, b = (cam.frame(wire_mm, rng).astype(float) - cam.clean(wire_mm) for _ in range(2))
    for n in (a, b):
        assert n.mean() == pytest.approx(0.0, abs=0.05)
        assert n.std() == pytest.approx(5.0, rel=0.03)
    assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.01
    again = cam.frame(wire_mm, np.random.default_rng(1)).astype(float) - cam.clean(wire_mm)
    assert np.array_equal(again, a)  # reproducible from the rng
    road = cam.roadmap(rng).astype(float)
    assert np.abs(road - cam.static)[265:286, 300:600].mean() < 5.0  # noise only: no wire
    assert (cam.frame(wire_mm, rng)[275, 300:600] < 80).all()


def test_bright_wire_style(camera):
    style = RenderStyle(size_px=SIZE, lumen_gray=60.0, wire_gray=230.0, noise_sigma=0.0,
                        illumination=0.0)
    cam = PhantomCamera(tube(), MM, SIZE, (0.0, 0.0), style)
    frame = cam.frame(cam.px_to_mm(np.array([[50.0, 270.3], [900.0, 270.3]])), None)
    assert frame[270, 480] > 200
    assert frame[290, 480] == 60 and frame[50, 480] == 90
    bump = frame.astype(float) - 60.0
    cols = np.arange(300, 660)
    assert np.abs(column_centroids(bump, np.full(cols.shape, 270.3), cols) - 270.3).max() < 0.05


def test_sizes_coordinates_and_clipping():
    arch = get_phantom("aortic-arch")
    cam = PhantomCamera(arch)
    rng = np.random.default_rng(0)
    road, frame = cam.roadmap(rng), cam.frame(np.array([[-50.0, 20.0], [500.0, 120.0]]), rng)
    assert road.shape == frame.shape == (1080, 1920)
    assert road.dtype == frame.dtype == np.uint8
    assert cam.static.dtype == np.float32
    p = np.array([[0.0, 0.0], [12.3, 45.6]])
    assert np.allclose(cam.mm_to_px(p), p / 0.2)
    assert np.allclose(cam.px_to_mm(cam.mm_to_px(p)), p)
    inside = lumen_mask(arch, 0.2) > 0
    assert ((cam.cover > 0.5) == inside).mean() > 0.9999  # pixel centres in the lumen
    off = cam.frame(np.array([[-90.0, -90.0], [-10.0, -50.0]]), None if not cam.style.noise_sigma
                    else rng)  # entirely outside the image
    assert off.shape == (1080, 1920)


def test_sim_bench_reports_step_and_frame():
    lines: list[str] = []
    result = run_sim_bench(repeats=2, echo=lines.append, start_mm=60.0)
    assert result["total_ms"] == pytest.approx(result["step_ms"] + result["render_ms"], rel=0.2)
    assert result["frame_period_ms"] == pytest.approx(33.33, abs=0.01)
    assert len(lines) == 5 and "30 FPS" in lines[-2]
    assert result["blur_ms"] > 0 and "the blur" in lines[-1]
    assert result["numpy_step_ms"] > 0 and "numpy reference" in lines[1]

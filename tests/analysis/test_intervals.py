"""The force intervals of analysed frames: measured from the frame (a noisier camera, a wider
interval), widened by the guidewire's EI tolerance, and holding the true force of a clean
synthetic scene."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lumenforce.analysis.pipeline import FrameAnalyzer
from lumenforce.core.calibration import Calibration
from lumenforce.core.profiles import get_profile
from lumenforce.core.segmentation.types import SegmentationParams
from lumenforce.core.uncertainty import MODEL_REL_SIGMA_ALONG, MODEL_REL_SIGMA_TIP, Z90
from lumenforce.sim.render import RenderStyle, render_frame, render_roadmap
from lumenforce.sim.scene import image_scene


@pytest.fixture(scope="module")
def scene():
    return image_scene()


def _analyse(scene, noise_sigma: float, ei_tolerance: float, seed: int = 0):
    style = RenderStyle(size_px=scene.size_px, noise_sigma=noise_sigma)
    rng = np.random.default_rng(seed)
    roadmap = render_roadmap(list(scene.walls_px), style, rng)
    material = {**get_profile("stiff-035").case_fields(), "diameter_mm": 0.89}
    analyzer = FrameAnalyzer(roadmap, Calibration.from_scale(scene.mm_per_px), scene.base_px,
                             material, SegmentationParams(contact_distance_px=3.0),
                             ei_tolerance=ei_tolerance)
    result = analyzer.analyze(render_frame(scene.wire_px, list(scene.walls_px), style, rng),
                              0, 0.0)
    assert result.status == "ok" and result.contacts
    return result


def _matched(scene, result) -> list[tuple[float, dict]]:
    """(true |F|, the estimated contact nearest it) per true contact."""
    out = []
    for _s, x, y, fx, fy in scene.truth:
        best = min(result.contacts, key=lambda c: math.hypot(c["x_mm"] - x, c["y_mm"] - y))
        assert math.hypot(best["x_mm"] - x, best["y_mm"] - y) < 3.0
        out.append((math.hypot(fx, fy), best))
    return out


def test_a_noisier_camera_gives_wider_intervals_measured_from_the_frame(scene):
    quiet = _analyse(scene, noise_sigma=2.0, ei_tolerance=0.0)
    noisy = _analyse(scene, noise_sigma=14.0, ei_tolerance=0.0)
    assert noisy.position_sigma_mm > quiet.position_sigma_mm
    # the measured part of each interval: its sigma without the model's constant relative
    # one (variances add; these scenes' contacts are along the wire, none end-on)
    assert MODEL_REL_SIGMA_TIP > MODEL_REL_SIGMA_ALONG
    measured = [[math.sqrt(max(((c["f_hi_N"] - c["f_N"]) / (Z90 * c["f_N"])) ** 2
                               - MODEL_REL_SIGMA_ALONG**2, 0.0)) for _, c in _matched(scene, r)]
                for r in (quiet, noisy)]
    assert np.median(measured[1]) > 1.2 * np.median(measured[0]) > 0


def test_the_ei_tolerance_widens_every_interval(scene):
    exact = _analyse(scene, noise_sigma=5.0, ei_tolerance=0.0)
    loose = _analyse(scene, noise_sigma=5.0, ei_tolerance=0.3)
    for (_, a), (_, b) in zip(_matched(scene, exact), _matched(scene, loose), strict=True):
        assert a["f_N"] == pytest.approx(b["f_N"], rel=1e-9)  # the estimate is the same
        assert b["f_hi_N"] - b["f_lo_N"] > (a["f_hi_N"] - a["f_lo_N"]) + 0.3 * a["f_N"]


def test_the_intervals_hold_the_true_forces_of_a_clean_scene(scene):
    result = _analyse(scene, noise_sigma=5.0, ei_tolerance=0.15)
    for truth, c in _matched(scene, result):
        assert c["f_lo_N"] <= c["f_N"] <= c["f_hi_N"]
        assert c["f_lo_N"] <= truth <= c["f_hi_N"], (truth, c)

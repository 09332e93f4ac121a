"""`lumenforce bench intervals`: how well the 90 % force intervals hold the true forces of the
clean synthetic scenes (rendered frames of a wire shaped by known loads, fresh camera noise
each draw, the wire's EI exact: ei_tolerance 0), per force band, with their median width
relative to the estimate and their cost. The twin's trials are scored by `bench twin`."""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from typing import Any

import numpy as np

from ..analysis.compare import Matches
from ..analysis.pipeline import FrameAnalyzer
from ..core.calibration import Calibration
from ..core.profiles import get_profile
from ..core.segmentation.types import SegmentationParams
from ..sim.load_scenes import SEPARATED_SPECS
from ..sim.render import RenderStyle, render_frame, render_roadmap
from ..sim.scene import image_scene
from .twin import BANDS_N, COVERAGE_RANGE, MATCH_MM, interval_figures

PROFILE = "stiff-035"  # the scenes' wire (normal_load_scene's default profile)


def scene_pairs(draws: int = 6, seed: int = 0) -> tuple[Matches, list[float]]:
    """Every true contact of every scene and draw matched to the nearest estimate within
    MATCH_MM (as Matches), and the intervals' cost per frame (s)."""
    rng = np.random.default_rng(seed)
    rows: list[tuple[float, ...]] = []
    cost: list[float] = []
    truths = 0
    material = {**get_profile(PROFILE).case_fields(), "diameter_mm": 0.89}
    for spec in SEPARATED_SPECS:
        scene = image_scene(spec)
        style = RenderStyle(size_px=scene.size_px)
        for _ in range(draws):
            analyzer = FrameAnalyzer(render_roadmap(list(scene.walls_px), style, rng),
                                     Calibration.from_scale(scene.mm_per_px), scene.base_px,
                                     material, SegmentationParams(contact_distance_px=3.0),
                                     ei_tolerance=0.0)
            result = analyzer.analyze(render_frame(scene.wire_px, list(scene.walls_px),
                                                   style, rng), 0, 0.0)
            cost.append(result.interval_seconds)
            for _s, x, y, fx, fy in scene.truth:
                truths += 1
                near = [c for c in result.contacts if result.status == "ok"
                        and math.hypot(c["x_mm"] - x, c["y_mm"] - y) <= MATCH_MM]
                if not near:
                    continue
                c = min(near, key=lambda c: math.hypot(c["x_mm"] - x, c["y_mm"] - y))
                rows.append((0, math.hypot(fx, fy), c["fn_N"],
                             math.hypot(c["x_mm"] - x, c["y_mm"] - y), math.hypot(fx, fy),
                             c["f_N"], c["f_lo_N"], c["f_hi_N"]))
    cols = np.array(rows, dtype=float).reshape(-1, 8).T
    return Matches(cols[0].astype(int), cols[1], cols[2], cols[3], truths, *cols[4:]), cost


def run_interval_bench(draws: int = 6, echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Print and return the coverage and width per band on the clean scenes."""
    matches, cost = scene_pairs(draws)
    figures = interval_figures(matches)
    echo(f"intervals on the clean synthetic scenes: {len(SEPARATED_SPECS)} scenes x {draws} "
         f"noise draws, {matches.truth} true contacts, {len(matches.frame)} matched "
         "(EI exact: ei_tolerance 0)")
    echo("  band          inside   median width / estimate   n")
    names = ["all", *(f"> {1e3 * lo:g} mN" if math.isinf(hi) else f"{1e3 * lo:g}-{1e3 * hi:g} mN"
                      for lo, hi in BANDS_N)]
    for name, c in zip(names, [figures["all"], *figures["bands"]], strict=True):
        inside = "   -  " if not c["n"] else f"{100 * c['coverage']:5.1f}%"
        echo(f"  {name:12s}  {inside}   {c['width']:6.2f}                  {c['n']:4d}")
    lo, hi = COVERAGE_RANGE
    met = all(lo <= b["coverage"] <= hi for b in figures["bands"] if b["n"])
    echo(f"  target: {100 * lo:.0f}-{100 * hi:.0f} % in every band: "
         f"{'met' if met else 'NOT met'}")
    cost_ms = 1e3 * statistics.median(cost)
    echo(f"  the intervals' cost: {cost_ms:.2f} ms a frame (median)")
    return {**figures, "met": met, "interval_ms": cost_ms}

"""`lumenforce bench segment`: median time of segmenting one 1080p frame on one core.

A synthetic camera frame (sim.render: 4 px dark wire, noise sigma 5, illumination ramp) of a
curved wire in a vessel with two wall contacts. The roadmap's boundary is computed once, as
in the live loop; each repeat is one segment_frame call (blur, lazy wire mask, moving-window
tracking, contacts). A plain 5x5 Gaussian blur of the same frame is timed in the same run as
a peer, so that the ratio carries across machines.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from ..analysis.config import CalibrationConfig, GuidewireConfig
from ..analysis.pipeline import FrameAnalyzer, build_analyzer
from ..core.segmentation import SegmentationParams, segment_frame, vessel_boundary
from ..service.config import RigConfig
from ..service.twin_rig import twin_spec
from ..sim.render import RenderStyle, offset_walls, render_frame, render_roadmap
from ..sim.truth import TWIN_CONTACT_DISTANCE_PX
from ..sim.twin_engine import TwinEngine

BASE_S_PX = 100.0


def bench_scene(wire_length_px: float = 450.0, seed: int = 0) -> dict[str, Any]:
    """Roadmap, frame (H, W) uint8, base point and the true wire polyline of the bench."""
    style = RenderStyle()
    r = 0.5 * style.wire_width_px
    t = np.arange(-20.0, 900.0, 0.5)
    path = np.stack([t, 540.0 + 70.0 * np.sin(t / 110.0)], axis=1)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    dip = [1.0 - np.exp(-0.5 * ((s - sc) / 25.0) ** 2) for sc in (250.0, 420.0)]
    walls = offset_walls(path, r + 6.0 * dip[0], r + 6.0 * dip[1])
    wire = path[s <= BASE_S_PX + wire_length_px]
    rng = np.random.default_rng(seed)
    base = path[int(np.searchsorted(s, BASE_S_PX))]
    return {"roadmap": render_roadmap(walls, style, rng),
            "frame": render_frame(wire, walls, style, rng), "base_px": base, "wire_px": wire}


def _interleaved_ms(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median ms of each function, timed in turn within every repeat (a drift of a shared
    machine hits them alike)."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: 1e3 * statistics.median(t) for name, t in times.items()}


ANALYSIS_TARGET = 4.0  # issue 15: the whole per-frame analysis within 4x the 5x5 blur
TWIN_FRAMES = 12  # the twin's wire going in 1/3 mm a frame (10 mm/s at 30 FPS), turning


def twin_sequence(frames: int = TWIN_FRAMES) -> tuple[FrameAnalyzer, list[np.ndarray]]:
    """The FrameAnalyzer the live service runs on its twin (default rig) and consecutive
    1080p frames of the twin's wire moving as the jog moves it, in contact with the wall."""
    rig = RigConfig()
    spec = twin_spec(rig)
    engine = TwinEngine(spec, insertion_mm=150.0)
    base = engine.base_px()
    segmentation = rig.segmentation.model_copy(
        update={"contact_distance_px": TWIN_CONTACT_DISTANCE_PX})
    analyzer = build_analyzer(engine.roadmap(), CalibrationConfig(mm_per_px=spec.mm_per_px),
                              base, GuidewireConfig(profile=rig.simulation.profile),
                              segmentation, rig.model)
    images = []
    for k in range(frames):
        engine.advance(150.0 + k / 3.0, k)
        image = np.zeros(spec.size_px, np.uint8)
        engine.render(image)
        images.append(image)
    return analyzer, images


def run_analysis_bench(repeats: int = 50, echo: Callable[[str], None] = print
                       ) -> dict[str, Any]:
    """Median ms of the whole per-frame analysis (FrameAnalyzer.analyze: undistort,
    segment, measure, inverse solve warm from the previous frame, tracking) on the twin's
    consecutive frames (played forth and back, so that each follows its neighbour), and of a
    5x5 blur of the same frames, interleaved, one core."""
    analyzer, images = twin_sequence()
    order = images + images[-2:0:-1]
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    times: dict[str, list[float]] = {"analysis": [], "blur": [], "intervals": []}
    statuses: list[str] = []
    contacts = 0
    try:
        for k in range(repeats + len(order)):  # the first pass warms the caches: not timed
            image = order[k % len(order)]
            t0 = time.perf_counter()
            result = analyzer.analyze(image, k, k / 30.0)
            t1 = time.perf_counter()
            cv2.GaussianBlur(image, (5, 5), 0)
            t2 = time.perf_counter()
            if k >= len(order):
                times["analysis"].append(t1 - t0)
                times["blur"].append(t2 - t1)
                times["intervals"].append(result.interval_seconds)
                statuses.append(result.status)
                contacts += len(result.contacts)
    finally:
        cv2.setNumThreads(threads)
    analysis_ms = 1e3 * statistics.median(times["analysis"])
    blur_ms = 1e3 * statistics.median(times["blur"])
    interval_ms = 1e3 * statistics.median(times["intervals"])
    out = {"analysis_ms": analysis_ms, "blur_ms": blur_ms, "ratio": analysis_ms / blur_ms,
           "interval_ms": interval_ms, "interval_share": interval_ms / analysis_ms,
           "ok_fraction": statuses.count("ok") / len(statuses),
           "contacts_per_frame": contacts / len(statuses), "repeats": repeats}
    echo(f"analysis bench: the twin's 1080p frames, {len(images)} consecutive ones played "
         f"forth and back, {out['contacts_per_frame']:.1f} contacts a frame, "
         f"{100 * out['ok_fraction']:.0f} % ok, one core, {repeats} repeats (interleaved)")
    echo(f"  whole analysis      {analysis_ms:7.2f} ms (median: segment + measure + solve)")
    echo(f"  of it, intervals    {interval_ms:7.2f} ms (median: the 90 % force intervals, "
         f"{100 * out['interval_share']:.0f} % of the analysis)")
    echo(f"  GaussianBlur 5x5    {blur_ms:7.2f} ms (median, same frames)")
    met = "met" if out["ratio"] <= ANALYSIS_TARGET else "NOT met"
    echo(f"  ratio               {out['ratio']:7.1f} x (target <= {ANALYSIS_TARGET:g}: {met})")
    return out


def run_segment_bench(repeats: int = 50, echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Median ms of segment_frame and of one 5x5 Gaussian blur of the same frame
    (interleaved), one core."""
    scene = bench_scene()
    params = SegmentationParams()
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        boundary = vessel_boundary(scene["roadmap"], params)
        frame, base = scene["frame"], scene["base_px"]
        result = segment_frame(frame, boundary, base, params)
        ms = _interleaved_ms({
            "segment": lambda: segment_frame(frame, boundary, base, params),
            "blur": lambda: cv2.GaussianBlur(frame, (5, 5), 0)}, repeats)
    finally:
        cv2.setNumThreads(threads)
    segment_ms, blur_ms = ms["segment"], ms["blur"]
    h, w = frame.shape
    out = {"segment_ms": segment_ms, "blur_ms": blur_ms, "ratio": segment_ms / blur_ms,
           "status": result.status, "wire_length_px": result.centerline.length_px,
           "contacts": len(result.contacts), "frame_px": (h, w), "repeats": repeats}
    echo(f"segment bench: {w}x{h} frame, {out['wire_length_px']:.0f} px wire tracked, "
         f"{out['contacts']} contacts, status {out['status']}, one core, {repeats} repeats "
         "(interleaved)")
    echo(f"  segment_frame       {segment_ms:7.2f} ms (median)")
    echo(f"  GaussianBlur 5x5    {blur_ms:7.2f} ms (median, same frame)")
    echo(f"  ratio               {out['ratio']:7.1f} x")
    return out

"""`lumenforce bench sim`: can the digital twin run at 30 FPS on one core?

One frame of the twin is one simulator step (the stiff 0.035" wire in the aortic-arch phantom,
pushed to ~150 mm first, then +1 mm per frame, i.e. ~30 mm/s at 30 FPS) plus one camera frame
of the resulting wire (1080p at 0.2 mm/px), timed with cv2 on a single thread. The live
twin's simulator runs the compiled kernels; the same steps on the numpy reference kernels (what
the scripted trials run) are timed beside them, interleaved.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import cv2
import numpy as np

from ..core.profiles import get_profile
from ..sim.camera_view import PhantomCamera
from ..sim.navigation import GuidewireSimulator, NavigationSettings
from ..sim.phantom_library import get_phantom

FRAME_PERIOD_MS = 1000.0 / 30.0


def run_sim_bench(repeats: int = 30, echo: Callable[[str], None] = print,
                  start_mm: float = 150.0, step_mm: float = 1.0) -> dict[str, float]:
    """Median step, render and total times (ms) over repeats frames, the reference kernels'
    step (numpy_step_ms) and the blur; also the frame period and the wire length at the end
    (mm)."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        phantom = get_phantom("aortic-arch")
        camera = PhantomCamera(phantom)
        material = get_profile("stiff-035").case_fields()
        sim = GuidewireSimulator(phantom, material)
        reference = GuidewireSimulator(phantom, material, NavigationSettings(kernels="numpy"))
        sim.step(start_mm, 0.0)
        rng = np.random.default_rng(0)
        camera.frame(sim.shape_world()[:, 1:3], rng)  # warm-up
        step_ms, render_ms, blur_ms, numpy_ms = [], [], [], []
        for k in range(1, repeats + 1):
            reference.state = sim.state  # the same step on the reference kernels
            t = time.perf_counter()
            reference.step(start_mm + k * step_mm, 0.0)
            numpy_ms.append(1e3 * (time.perf_counter() - t))
            t0 = time.perf_counter()
            sim.step(start_mm + k * step_mm, 0.0)
            wire = sim.shape_world()[:, 1:3]
            t1 = time.perf_counter()
            image = camera.frame(wire, rng)
            t2 = time.perf_counter()
            cv2.GaussianBlur(image, (5, 5), 0)  # the reference operation, same frame
            t3 = time.perf_counter()
            step_ms.append(1e3 * (t1 - t0))
            render_ms.append(1e3 * (t2 - t1))
            blur_ms.append(1e3 * (t3 - t2))
    finally:
        cv2.setNumThreads(threads)
    result = {"step_ms": float(np.median(step_ms)), "render_ms": float(np.median(render_ms)),
              "total_ms": float(np.median(np.add(step_ms, render_ms))),
              "frame_period_ms": FRAME_PERIOD_MS, "insertion_mm": start_mm + repeats * step_mm,
              "blur_ms": float(np.median(blur_ms)), "numpy_step_ms": float(np.median(numpy_ms))}
    echo(f"sim bench: aortic-arch, stiff-035, {start_mm:.0f} -> {result['insertion_mm']:.0f} mm "
         f"in {step_mm:g} mm steps, 1080p frames, 1 thread, medians of {repeats}")
    echo(f"  simulator step  {result['step_ms']:7.2f} ms  (numpy reference kernels "
         f"{result['numpy_step_ms']:.2f} ms, {result['numpy_step_ms'] / result['step_ms']:.1f}x)")
    echo(f"  camera frame    {result['render_ms']:7.2f} ms")
    verdict = "fits" if result["total_ms"] <= FRAME_PERIOD_MS else "does NOT fit"
    echo(f"  step + frame    {result['total_ms']:7.2f} ms  vs {FRAME_PERIOD_MS:.1f} ms at 30 FPS: "
         f"{verdict} ({result['total_ms'] / FRAME_PERIOD_MS:.0%} of the period)")
    echo(f"  5x5 blur of the same 1080p frames {result['blur_ms']:.2f} ms (interleaved): step "
         f"{result['step_ms'] / result['blur_ms']:.1f}x, frame "
         f"{result['render_ms'] / result['blur_ms']:.1f}x, both "
         f"{result['total_ms'] / result['blur_ms']:.1f}x the blur")
    return result

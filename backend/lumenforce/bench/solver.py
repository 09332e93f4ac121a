"""`lumenforce bench solver`: median cold and warm solve times of the inverse problem.

A 250 mm guidewire (the built-in stiff 0.035" profile) pressed into a vessel scene with four
wall contacts; each "frame" perturbs the measurements by 0.02 mm (a tenth of a pixel), as
successive camera frames do: contact points, and for wall contacts also their arc lengths and
the wire's length, so each frame has its own mesh. Cold solves start from nothing; warm solves
start from the previous frame's result, as the live loop does. Pinned points (the paper's
literal boundary conditions) are timed on the same frames for comparison; OpenSees, if
installed, solves the pinned case at the element count it needs for the same reactions.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..core.fem import solve_case
from ..core.fem.case import DEFAULT_ELEMENTS, parse_case
from ..core.fem.newton import NewtonSettings
from ..core.fem.solve import result_dict, solve_parsed
from ..sim.load_scenes import Scene, vessel_scene

NOISE_MM = 0.02


def _frames(scene: Scene, kind: str, count: int, seed: int) -> list[dict[str, Any]]:
    """Successive frames of a still scene as the camera measures it: point positions with
    NOISE_MM of noise; for contacts also their arc lengths and the wire length (tip) with
    the same noise, so that every frame has its own mesh, as in the live loop."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(count):
        items = scene.contacts() if kind == "contacts" else scene.prescribed()
        for item in items:
            item["x_mm"] += float(rng.normal(0.0, NOISE_MM))
            item["y_mm"] += float(rng.normal(0.0, NOISE_MM))
            if kind == "contacts":
                item["s_mm"] += float(rng.normal(0.0, NOISE_MM))
        frame = {**scene.material, kind: items}
        if kind == "contacts":
            frame["length_mm"] = scene.material["length_mm"] + float(rng.normal(0.0, NOISE_MM))
        frames.append(frame)
    return frames


def _solver(kernels: str) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """solve_case (the compiled kernels), or the same steps on the numpy reference kernels."""
    if kernels == "compiled":
        return solve_case
    settings = NewtonSettings(kernels=kernels)

    def solve(case: dict[str, Any]) -> dict[str, Any]:
        t0 = time.perf_counter()
        parsed = parse_case(case)
        model, solution = solve_parsed(parsed, settings=settings)
        return result_dict(parsed, model, solution, time.perf_counter() - t0)
    return solve


def _time(frames: list[dict[str, Any]], warm: bool, kernels: str = "compiled"
          ) -> tuple[float, float]:
    """Median seconds and median iterations over the frames (warm: each from the previous)."""
    solve = _solver(kernels)
    previous = solve(frames[0])
    seconds, iterations = [], []
    for case in frames[1:]:
        if warm:
            case = {**case, "initial": previous}
        t0 = time.perf_counter()
        result = solve(case)
        seconds.append(time.perf_counter() - t0)
        iterations.append(result["iterations"])
        previous = result
    return statistics.median(seconds), statistics.median(iterations)


def _warm_pair(frames: list[dict[str, Any]]) -> tuple[float, float]:
    """Median warm seconds of the compiled and the numpy kernels, each frame solved by both
    in turn (a shared machine's slow moments then hit both alike)."""
    solvers = {k: _solver(k) for k in ("compiled", "numpy")}
    previous = {k: solve(frames[0]) for k, solve in solvers.items()}
    seconds: dict[str, list[float]] = {k: [] for k in solvers}
    for case in frames[1:]:
        for kernels, solve in solvers.items():
            t0 = time.perf_counter()
            previous[kernels] = solve({**case, "initial": previous[kernels]})
            seconds[kernels].append(time.perf_counter() - t0)
    return statistics.median(seconds["compiled"]), statistics.median(seconds["numpy"])


def _reaction_error(result: dict[str, Any], reference: dict[str, Any]) -> float:
    got = np.array([[r["fx_N"], r["fy_N"]] for r in result["reactions"]])
    ref = np.array([[r["fx_N"], r["fy_N"]] for r in reference["reactions"]])
    return float((np.hypot(*(got - ref).T) / np.hypot(*ref.T)).max())


def _opensees(scene: Scene, our_case: dict[str, Any], our_seconds: float,
              echo: Callable[[str], None]) -> None:
    from .opensees_ref import load_opensees, solve_pinned_opensees

    try:
        ops = load_opensees()
        ops.logFile(os.devnull, "-noEcho")  # its divergence warnings (it retries) are noise here
    except ImportError as exc:
        echo(f"OpenSees: skipped ({exc})")
        return
    reference = solve_case({**our_case, "elements": 3200})
    ours = solve_case(our_case)
    target = max(_reaction_error(ours, reference), 1e-3)
    echo(f"OpenSees comparison (pinned, straight wire): our default mesh is within "
         f"{100 * _reaction_error(ours, reference):.3f} % of a 3200-element reference")
    for n in (100, 200, 400, 800, 1600, 3200):
        runs = [solve_pinned_opensees(our_case, n) for _ in range(3)]
        err = _reaction_error(runs[0], reference)
        seconds = statistics.median(r["seconds"] for r in runs)
        echo(f"  OpenSees {n:5d} elements: {seconds * 1e3:8.1f} ms, reaction error "
             f"{100 * err:.3f} %")
        if err <= target:
            diff = max(abs(a[k] - b[k]) for a, b in zip(runs[0]["reactions"], ours["reactions"],
                                                         strict=True) for k in ("fx_N", "fy_N"))
            echo(f"  at equal accuracy: OpenSees {seconds * 1e3:.1f} ms vs LumenForce cold "
                 f"{our_seconds * 1e3:.2f} ms -> ratio {seconds / our_seconds:.0f}x; "
                 f"largest reaction difference {diff:.2e} N")
            return
    echo("  OpenSees did not reach the same accuracy within 3200 elements")


def run_solver_bench(repeats: int = 200, elements: int | None = None,
                     compare_opensees: bool = True,
                     echo: Callable[[str], None] = print) -> dict[str, float]:
    """Print and return the median cold/warm times (ms) for wall contacts and pinned points."""
    scene = vessel_scene(elements=elements)
    mesh = elements or DEFAULT_ELEMENTS
    echo(f"solver bench: 250 mm guidewire, {mesh} elements, 4 contacts, "
         f"{repeats} frames with {NOISE_MM} mm point noise; medians")
    out: dict[str, float] = {}
    for kind in ("contacts", "prescribed"):
        frames = _frames(scene, kind, repeats + 1, seed=1)
        cold, cold_it = _time(frames, warm=False)
        warm, warm_it = _time(frames, warm=True)
        label = "wall contacts" if kind == "contacts" else "pinned points"
        echo(f"  {label:14s} cold {cold * 1e3:7.3f} ms ({cold_it:.0f} it)   "
             f"warm {warm * 1e3:7.3f} ms ({warm_it:.0f} it)   warm/cold {warm / cold:.2f}")
        out[f"{kind}_cold_ms"] = cold * 1e3
        out[f"{kind}_warm_ms"] = warm * 1e3
    compiled, reference = _warm_pair(_frames(scene, "contacts", repeats + 1, seed=1))
    out["contacts_warm_numpy_ms"] = reference * 1e3
    echo(f"  wall contacts warm, numpy reference kernels {reference * 1e3:7.3f} ms vs compiled "
         f"{compiled * 1e3:7.3f} ms on the same frames, interleaved: {reference / compiled:.2f}x")
    echo("  targets: warm <= 1 ms, cold <= 5 ms (one core)")
    if compare_opensees:
        straight = {k: v for k, v in scene.material.items() if k != "rest_curvature"}
        pinned = {**straight, "prescribed": scene.prescribed()}
        _opensees(scene, pinned, out["prescribed_cold_ms"] / 1e3, echo)
    return out

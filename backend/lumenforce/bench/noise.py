"""`lumenforce bench noise`: force errors of wall contacts vs pinned points under point noise.

Pinning both coordinates of a material point makes a nearly inextensible wire carry any
position error along it as axial force; a frictionless wall contact imposes only the normal
displacement. Both are solved on the same noisy measurements of the same scenes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.fem import solve_case
from ..sim.load_scenes import Scene, vessel_scene


def noise_scenes() -> list[Scene]:
    """Three vessel scenes with four contacts each (tips deflected 16-90 mm)."""
    return [vessel_scene(),
            vessel_scene(((50.0, 120.0, 0.006), (150.0, 220.0, 0.004))),
            vessel_scene(((40.0, 110.0, -0.01), (140.0, 230.0, 0.012)),
                         (80.0, 130.0, 175.0, 225.0))]


def noise_study(scenes: list[Scene], sigma_mm: float = 0.05, draws: int = 12,
                seed: int = 0) -> dict[str, np.ndarray]:
    """Relative force errors |F - F_true| / |F_true| of every contact, for both kinds."""
    rng = np.random.default_rng(seed)
    errors: dict[str, list[float]] = {"contacts": [], "prescribed": []}
    for scene in scenes:
        truth = np.hypot(*scene.forces_N.T)
        for _ in range(draws):
            noise = rng.normal(0.0, sigma_mm, size=(len(truth), 2))
            for kind, items, key in (("contacts", scene.contacts(), "contact_forces"),
                                     ("prescribed", scene.prescribed(), "reactions")):
                for item, (dx, dy) in zip(items, noise, strict=True):
                    item["x_mm"] += dx
                    item["y_mm"] += dy
                result = solve_case({**scene.material, kind: items})
                got = np.array([[f["fx_N"], f["fy_N"]] for f in result[key]])
                errors[kind] += list(np.hypot(*(got - scene.forces_N).T) / truth)
    return {kind: np.array(values) for kind, values in errors.items()}


def run_noise_bench(sigma_mm: float = 0.05, draws: int = 40,
                    echo: Callable[[str], None] = print) -> None:
    scenes = noise_scenes()
    errors = noise_study(scenes, sigma_mm, draws)
    echo(f"noise study: {len(scenes)} scenes x 4 contacts x {draws} draws, "
         f"{sigma_mm} mm Gaussian noise on x and y of each measured point")
    echo("  kind             median      90th pct      max")
    for kind, label in (("contacts", "wall contacts"), ("prescribed", "pinned points")):
        e = 100 * errors[kind]
        echo(f"  {label:14s} {np.median(e):8.2f} %  {np.percentile(e, 90):9.2f} %  "
             f"{e.max():9.1f} %")

"""`lumenforce bench convergence`: inverse reactions against the continuum answer vs mesh size.

The inverse problem is sensitive to discretisation (a nearly inextensible wire turns tiny
chord-length errors into axial force), so its error is measured against an independent
continuum solution (`core.continuum`, multiple shooting of the Reissner beam) on realistic
guidewire cases: the built-in stiff 0.035" profile with its angled tip, EA and kGA, with
several wall contacts (normal-load scenes) and with several pinned points (forward continuum
solves of random loads that deflect the tip 20-80 mm).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.continuum import solve_continuum
from ..core.fem import solve_case
from ..core.profiles import get_profile
from ..sim.load_scenes import NORMAL_LOAD_SPECS, normal_load_scene

MATERIAL: dict[str, Any] = {"length_mm": 250.0, **get_profile("zipwire-stiff-035").case_fields()}
ELEMENT_COUNTS = (25, 50, 100, 200, 400)


@dataclass(frozen=True)
class ReferenceCase:
    """A case for the FEM and the continuum's forces for it, (k, 2), in case order."""

    kind: str  # "contacts" or "prescribed"
    case: dict[str, Any]
    forces_N: np.ndarray


def contact_references() -> list[ReferenceCase]:
    """Wall contacts where the continuum wire, under loads normal to it, passes.

    The load directions are found on a fine FEM mesh (normal to the wire to ~1e-6 rad); the
    continuum then solves the forward problem with those loads, and its positions at the load
    points are the measured contacts: the loads are the exact answer.
    """
    out = []
    for spec in NORMAL_LOAD_SPECS:
        scene = normal_load_scene(spec)
        loads = [{"s_mm": float(s), "fx_N": float(f[0]), "fy_N": float(f[1])}
                 for s, f in zip(scene.s_mm, scene.forces_N, strict=True)]
        shape = np.array(solve_continuum({**scene.material, "loads": loads}, rtol=1e-12,
                                         guess={"shape": scene.shape.tolist()})["shape"])
        contacts = []
        for s, n in zip(scene.s_mm, scene.normals, strict=True):
            row = shape[np.argmin(np.abs(shape[:, 0] - s))]
            contacts.append({"s_mm": float(s), "x_mm": float(row[1]), "y_mm": float(row[2]),
                             "nx": float(n[0]), "ny": float(n[1])})
        out.append(ReferenceCase("contacts", {**scene.material, "contacts": contacts},
                                 scene.forces_N))
    return out


def random_loads(count: int, seed: int = 3, min_loads: int = 2) -> list[list[dict[str, float]]]:
    """Load sets of min_loads-5 point loads that deflect the tip 20-80 mm from its rest shape
    (built-in stiff 0.035" profile, 250 mm)."""
    rest_tip = np.array(solve_case(MATERIAL)["shape"][-1][1:3])
    rng = np.random.default_rng(seed)
    found: list[list[dict[str, float]]] = []
    while len(found) < count:
        k = int(rng.integers(min_loads, 6))
        s = np.sort(rng.choice(np.arange(60.0, 250.0, 5.0), size=k, replace=False))
        f = rng.normal(0.0, 0.03, size=(k, 2))
        loads = [{"s_mm": float(a), "fx_N": float(b[0]), "fy_N": float(b[1])}
                 for a, b in zip(s, f, strict=True)]
        tip = np.array(solve_case({**MATERIAL, "loads": loads})["shape"][-1][1:3])
        if 20.0 <= np.hypot(*(tip - rest_tip)) <= 80.0:
            found.append(loads)
    return found


def pinned_references(count: int = 3) -> list[ReferenceCase]:
    """Points where the continuum wire under known loads passes; the loads are the answer."""
    out = []
    for loads in random_loads(count):
        shape = np.array(solve_continuum({**MATERIAL, "loads": loads}, rtol=1e-12)["shape"])
        points = [{"s_mm": ld["s_mm"],
                   "x_mm": float(shape[np.argmin(np.abs(shape[:, 0] - ld["s_mm"])), 1]),
                   "y_mm": float(shape[np.argmin(np.abs(shape[:, 0] - ld["s_mm"])), 2])}
                  for ld in loads]
        forces = np.array([[ld["fx_N"], ld["fy_N"]] for ld in loads])
        out.append(ReferenceCase("prescribed", {**MATERIAL, "prescribed": points}, forces))
    return out


def relative_errors(reference: ReferenceCase, elements: int | None) -> np.ndarray:
    """|F_fem - F_ref| / |F_ref| per point, for the FEM on `elements` (None: the default)."""
    case = dict(reference.case)
    if elements is not None:
        case["elements"] = elements
    result = solve_case(case)
    key = "contact_forces" if reference.kind == "contacts" else "reactions"
    got = np.array([[f["fx_N"], f["fy_N"]] for f in result[key]])
    return np.hypot(*(got - reference.forces_N).T) / np.hypot(*reference.forces_N.T)


def convergence_table(references: list[ReferenceCase],
                      counts: tuple[int, ...] = ELEMENT_COUNTS) -> list[tuple[int, float, float]]:
    """Rows (elements, max error, median error) over all points of all references."""
    rows = []
    for n in counts:
        errors = np.concatenate([relative_errors(ref, n) for ref in references])
        rows.append((n, float(errors.max()), float(np.median(errors))))
    return rows


def observed_order(rows: list[tuple[int, float, float]]) -> float:
    """Slope of log(max error) against log(h) (h ~ 1 / elements)."""
    n = np.array([r[0] for r in rows], dtype=float)
    err = np.array([r[1] for r in rows])
    keep = err > 1e-9  # below that the reference's own tolerance shows
    return float(-np.polyfit(np.log(n[keep]), np.log(err[keep]), 1)[0])


def run_convergence_bench(echo: Callable[[str], None] = print) -> None:
    for label, refs in (("wall contacts", contact_references()),
                        ("pinned points", pinned_references())):
        rows = convergence_table(refs)
        points = sum(len(r.forces_N) for r in refs)
        echo(f"{label}: {len(refs)} cases, {points} points; relative force error vs continuum")
        echo("  elements    max error  median error")
        for n, worst, median in rows:
            echo(f"  {n:8d}   {100 * worst:9.2e} %  {100 * median:9.2e} %")
        echo(f"  observed order (max error): {observed_order(rows):.2f}")

"""The inverse solve of one frame (pure: measured wire in, contact forces out).

Three physical rules decide which contacts the solve keeps and how it holds them:
- a wall cannot pull: while some contact's normal force is negative, the most negative one is
  released (it was not touching: a corner, a wire only grazing the wall) and the rest
  re-solved;
- a tip pressed into the wall is held at the wire's end (the touching point does not slide
  back along the wire, which would let the tip pass through the wall);
- where that held end still slides more than TIP_PIN_MM along the wall away from where it is
  seen (the wall's friction holds it there), it is pinned there: both coordinates imposed.
The start is warm (the previous frame's solution) when that gives a plausible fit, else the
geometric one; the better of the two otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import ConvergenceError
from .fem.case import BeamCase
from .fem.frame import BaseFrame, beam_result_to_world
from .fem.solve import BeamResult, solve_beam
from .model_prep import (
    MeasuredWire,
    build_case,
    contact_forces_world,
    fit_base_frame,
    material_case,
    shape_error,
)

PLAUSIBLE_RMSE_MM = 2.0  # a model shape farther than this from the measured one is suspect
TIP_PIN_MM = 0.3  # a held tip that slides farther than this along its wall is pinned there


@dataclass
class InverseFit:
    """One inverse solve: the solution (base frame: the next frame's warm start), per used
    contact its force (image frame), the used contacts' indices into the measured ones, which
    of them were pinned, the model shape [s, x, y, phi] (image frame), the case, the shape
    errors against the measurement, and how many contacts were released."""

    solved: BeamResult
    forces: list[dict[str, float]]
    used: list[int]
    pinned: frozenset[int]
    world_shape: np.ndarray
    case: BeamCase
    rmse_mm: float
    maxe_mm: float
    dropped: int
    frame: BaseFrame | None = None


def fit_contacts(measured: MeasuredWire, material: dict[str, Any] | BeamCase,
                 kind: str = "wall", start: BeamResult | None = None,
                 frame: BaseFrame | None = None) -> InverseFit:
    """One solve from `start` (an earlier solution in the base frame; None: geometric) with
    the rules of the module docstring. material: case fields or their material_case for this
    wire; frame: the base frame when already fitted to this measurement."""
    if not isinstance(material, BeamCase):
        material = material_case(material, measured.length_mm)
    if frame is None:
        frame = fit_base_frame(measured.centerline_mm, measured.s_mm,
                               proximal_mm=measured.proximal_mm)
    keep = list(range(len(measured.contacts)))
    pinned: set[int] = set()
    released: set[int] = set()  # for good: pulling even when pinned, or not a tip
    dropped = 0
    while True:
        subset = replace(measured, contacts=tuple(measured.contacts[i] for i in keep))
        local_pins = frozenset(k for k, i in enumerate(keep) if i in pinned)
        case, frame, used_subset = build_case(
            subset, material, kind, None if start is None else start.warm_start(),
            pinned=local_pins, frame=frame)
        solved = solve_beam(case)
        world_result = beam_result_to_world(solved, frame)
        forces = contact_forces_world(world_result, subset, used_subset)
        used = [keep[i] for i in used_subset]
        world = world_result.shape
        start = solved
        pulling = [k for k, f in enumerate(forces) if f["fn_N"] < 0.0]
        if kind == "wall" and pulling:
            worst = used[min(pulling, key=lambda k: forces[k]["fn_N"])]
            keep.remove(worst)
            if worst in pinned or not measured.contacts[worst].at_tip:
                released.add(worst)
            pinned.discard(worst)
            dropped += 1
            continue
        # a tip held (or released) whose end the solve moves away from where it is seen
        slid = [i for i, c in enumerate(measured.contacts)
                if c.at_tip and i not in pinned and i not in released
                and math.dist(world[-1, 1:3], c.point_mm) > TIP_PIN_MM]
        if kind == "wall" and slid:
            pinned.update(slid)
            keep = sorted(set(keep) | set(slid))
            dropped -= sum(i not in used for i in slid)  # taken back
            continue
        rmse, maxe = shape_error(measured, world)
        return InverseFit(solved, forces, used, frozenset(pinned), world, case, rmse, maxe,
                          dropped, frame)


def solve_frame(measured: MeasuredWire, material: dict[str, Any], kind: str = "wall",
                previous: BeamResult | None = None) -> InverseFit:
    """The inverse solve on the physical branch: warm from `previous` (the last frame's
    `InverseFit.solved`) when that gives a plausible fit (nothing released, the model shape on
    the measured one), else from the geometric start; the better of the two otherwise. Raises
    ConvergenceError when neither converges (CaseError for an invalid material)."""
    base = material_case(material, measured.length_mm)  # validated once for both starts
    frame = fit_base_frame(measured.centerline_mm, measured.s_mm,
                           proximal_mm=measured.proximal_mm)
    starts = [previous, None] if previous is not None else [None]
    best: InverseFit | None = None
    error: ConvergenceError | None = None
    for start in starts:
        try:
            fit = fit_contacts(measured, base, kind, start, frame)
        except ConvergenceError as exc:
            error = exc
            continue
        if not fit.dropped and fit.rmse_mm <= PLAUSIBLE_RMSE_MM:
            return fit
        if best is None or (fit.dropped, fit.rmse_mm) < (best.dropped, best.rmse_mm):
            best = fit
    if best is None:
        assert error is not None
        raise error
    return best

"""solve_case: the public solver entry point (case dict in, result dict out)."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from ...errors import ConvergenceError
from .case import BeamCase, parse_case
from .contact import WallContact
from .mesh import BeamModel, build_model, node_positions
from .newton import NewtonSettings, NewtonSolver, Problem, Solution
from .profile import ArcProfile
from .start import geometric_state, rest_state, warm_multipliers, warm_state

REMESH_FRACTION = 0.05  # of the local element: how far a touching point may sit from a node


def model_for(case: BeamCase, contact_s_mm: np.ndarray | None = None) -> BeamModel:
    """Mesh with nodes exactly at every prescribed point and load, and at the contacts' arc
    lengths (their guesses unless given): a point force inside an element costs ~1 % of it."""
    required = np.concatenate([case.prescribed[:, 0], case.loads[:, 0]])
    soft = case.contacts[:, 0] if contact_s_mm is None else contact_s_mm
    s_nodes = node_positions(case.length_mm, case.elements, required, soft)
    ei = ArcProfile.from_tip_table(case.ei_profile, case.length_mm)
    curvature = (ArcProfile.constant(0.0, case.length_mm) if case.rest_curvature is None
                 else ArcProfile.from_tip_table(case.rest_curvature, case.length_mm))
    return build_model(case.length_mm, s_nodes, ei, curvature, case.ea_N, case.kga_N)


def problem_for(case: BeamCase, model: BeamModel) -> Problem:
    loads = np.zeros(3 * model.n_nodes)
    for s, fx, fy in case.loads:
        j = model.node_index(s)
        loads[3 * j] += fx
        loads[3 * j + 1] += fy
    nodes = np.array([model.node_index(s) for s in case.prescribed[:, 0]], dtype=int)
    held = (case.contact_held if len(case.contact_held) == len(case.contacts)
            else np.zeros(len(case.contacts), bool))
    contacts = tuple(WallContact(np.array(row[1:3]), np.array(row[3:5]), float(row[0]),
                                 bool(h)) for row, h in zip(case.contacts, held, strict=True))
    return Problem(model, loads, nodes, case.prescribed[:, 1:3].copy(), contacts)


def solve_parsed(case: BeamCase, *, start: str = "auto", settings: NewtonSettings | None = None,
                 increments: int | None = None) -> tuple[BeamModel, Solution]:
    """Solve a validated case. start: "auto" (warm if given, else geometric), "geometric",
    "warm", or "rest": straight-line ramps of the prescribed points from the rest shape, the
    naive loading path (with `increments` equal steps, as a fixed-step FE analysis would).

    When a contact's touching point ends up away from a node, the mesh is rebuilt with nodes
    there and the solve continues from the solution (at most twice)."""
    model, solution = _solve_on(case, model_for(case), start, settings, increments)
    for _ in range(2):
        touch = solution.contact_terms.s_mm
        if not len(touch) or _nodes_at(model, touch):
            break
        remeshed = model_for(case, touch)
        earlier = {"shape": np.column_stack([model.s_mm, solution.xy, solution.psi]),
                   "contact_forces": _contact_forces(case, solution)}
        model, solution = _solve_on(replace(case, initial=earlier), remeshed, "warm", settings,
                                    None)
    _check_strain(model, solution)
    return model, solution


def _nodes_at(model: BeamModel, s_mm: np.ndarray) -> bool:
    """Whether every s lies within REMESH_FRACTION of an element from a node."""
    j = np.clip(np.searchsorted(model.s_mm, s_mm), 1, model.n_nodes - 1)
    gap = np.minimum(np.abs(model.s_mm[j] - s_mm), np.abs(model.s_mm[j - 1] - s_mm))
    return bool(np.all(gap <= REMESH_FRACTION * model.arc0_mm[j - 1]))


def _solve_on(case: BeamCase, model: BeamModel, start: str, settings: NewtonSettings | None,
              increments: int | None) -> tuple[BeamModel, Solution]:
    problem = problem_for(case, model)
    measured = np.vstack([case.prescribed, case.contacts[:, :3]])
    lam0 = np.zeros(len(problem.contacts))
    attempts: list[str]
    if start == "auto":
        attempts = ["warm", "geometric"] if case.initial is not None else ["geometric"]
    else:
        attempts = [start]
    last_error: ConvergenceError | None = None
    for kind in attempts:
        if kind == "warm":
            if case.initial is None:
                raise ValueError("start='warm' needs case['initial']")
            xy, psi = warm_state(model, case.initial)
            lam0 = warm_multipliers(case.initial, case.contacts[:, 3:5])
        elif kind == "geometric":
            xy, psi = geometric_state(model, measured)
        elif kind == "rest":
            xy, psi = rest_state(model)
        else:
            raise ValueError(f"unknown start {kind!r}")
        solver = NewtonSolver(problem, settings)
        try:
            return model, solver.solve(xy, psi, lam0, increments)
        except ConvergenceError as exc:
            last_error = exc
    assert last_error is not None
    raise last_error


def _contact_forces(case: BeamCase, sol: Solution) -> list[dict[str, float]]:
    terms = sol.contact_terms
    out = []
    for k, lam in enumerate(sol.multipliers):
        normal = case.contacts[k, 3:5]
        fx, fy = float(lam * normal[0]), float(lam * normal[1])
        out.append({"s_mm": float(terms.s_mm[k]), "x_mm": float(terms.xy_mm[k, 0]),
                    "y_mm": float(terms.xy_mm[k, 1]), "fx_N": fx, "fy_N": fy,
                    "f_N": math.hypot(fx, fy)})
    return out


MAX_AXIAL_STRAIN = 0.05  # beyond the elastic range of nitinol: the data, not the wire, is wrong


def _check_strain(model: BeamModel, solution: Solution) -> None:
    """An equilibrium that stretches the wire by percents is not a small-strain elastic one:
    the measured points are farther apart (or closer) than the wire's length allows."""
    strain = solution.elements.axial_N / model.ea_N
    worst = int(np.argmax(np.abs(strain)))
    if abs(strain[worst]) > MAX_AXIAL_STRAIN:
        s_mid = 0.5 * (model.s_mm[worst] + model.s_mm[worst + 1])
        raise ConvergenceError(
            f"the equilibrium strains the wire axially by {100 * strain[worst]:.1f} % at "
            f"s = {s_mid:.1f} mm (limit {100 * MAX_AXIAL_STRAIN:.0f} %): the prescribed points "
            "do not fit the wire's length", solution.residual_history)


def result_dict(case: BeamCase, model: BeamModel, sol: Solution, seconds: float
                ) -> dict[str, Any]:
    """The contract's result layout, in the base frame."""
    support = sol.support_force
    reactions = []
    for s in case.prescribed[:, 0]:
        j = model.node_index(s)
        fx, fy = float(support[3 * j]), float(support[3 * j + 1])
        reactions.append({"s_mm": float(s), "fx_N": fx, "fy_N": fy, "f_N": math.hypot(fx, fy)})
    contact_forces = _contact_forces(case, sol)
    el = sol.elements
    s1, s2 = model.s_mm[:-1], model.s_mm[1:]
    m_start, m_end = el.moment_Nmm[:, 0], el.moment_Nmm[:, 1]
    shear = (m_start - m_end) / el.chord_mm
    internal = np.column_stack([0.5 * (s1 + s2), el.axial_N, shear, 0.5 * (m_start + m_end)])
    node_moment = np.zeros(model.n_nodes)
    np.maximum.at(node_moment, np.arange(model.n_elements), np.abs(m_start))
    np.maximum.at(node_moment, np.arange(1, model.n_nodes), np.abs(m_end))
    j_max = int(np.argmax(node_moment))
    inertia = math.pi * case.diameter_mm**4 / 64.0
    stress = float(node_moment[j_max] * case.diameter_mm / 2.0 / inertia)
    shape = np.column_stack([model.s_mm, sol.xy, sol.psi])
    return {
        "reactions": reactions,
        "contact_forces": contact_forces,
        "base_reaction": {"fx_N": float(support[0]), "fy_N": float(support[1]),
                          "m_Nmm": float(support[2])},
        "shape": shape.tolist(),
        "internal": internal.tolist(),
        "max_stress_MPa": stress,
        "max_stress_s_mm": float(model.s_mm[j_max]),
        "strain_energy_Nmm": float(el.energy_Nmm.sum()),
        "iterations": int(sol.iterations),
        "converged": True,
        "seconds": seconds,
    }


def solve_case(case: dict[str, Any]) -> dict[str, Any]:
    """Solve a beam case (forward loads, pinned points, wall contacts); see the README contract.

    Raises CaseError for a case that does not match the schema and ConvergenceError when no
    equilibrium is found; never returns a partial or NaN result.
    """
    t0 = time.perf_counter()
    parsed = parse_case(case)
    model, sol = solve_parsed(parsed)
    result = result_dict(parsed, model, sol, 0.0)
    result["seconds"] = time.perf_counter() - t0
    return result

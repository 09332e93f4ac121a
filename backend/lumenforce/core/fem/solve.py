"""The solver entry points: solve_beam (a BeamCase in, a typed BeamResult out: the inverse's
thin path) and solve_case, the public contract (case dict in, result dict out) over it."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ...errors import ConvergenceError
from .case import BeamCase, WarmStart, parse_case
from .contact import WallContact
from .mesh import BeamModel, build_model, node_positions
from .newton import NewtonSettings, NewtonSolver, Problem, Solution
from .profile import ArcProfile
from .start import geometric_state, rest_state, warm_state

REMESH_FRACTION = 0.05  # of the local element: how far a touching point may sit from a node


def model_for(case: BeamCase, contact_s_mm: np.ndarray | None = None) -> BeamModel:
    """Mesh with nodes exactly at every prescribed point and load, and at the contacts' arc
    lengths (their guesses unless given): a point force inside an element costs ~1 % of it."""
    required = np.concatenate([case.prescribed[:, 0], case.loads[:, 0]])
    soft = case.contacts[:, 0] if contact_s_mm is None else contact_s_mm
    return model_on_nodes(case, node_positions(case.length_mm, case.elements, required, soft))


def model_on_nodes(case: BeamCase, s_nodes: np.ndarray) -> BeamModel:
    """The case's wire meshed with nodes at `s_nodes` (mm from the base)."""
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
    return Problem(model, loads, nodes, case.prescribed[:, 1:3].copy(), walls_of(case))


def walls_of(case: BeamCase) -> tuple[WallContact, ...]:
    """The case's wall contacts as the solver takes them."""
    held = (case.contact_held if len(case.contact_held) == len(case.contacts)
            else np.zeros(len(case.contacts), bool))
    return tuple(WallContact(np.array(row[1:3]), np.array(row[3:5]), float(row[0]), bool(h))
                 for row, h in zip(case.contacts, held, strict=True))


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
        earlier = WarmStart(np.column_stack([model.s_mm, solution.xy, solution.psi]),
                            _contact_forces_N(case, solution))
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
            xy, psi = warm_state(model, {"shape": case.initial.shape})
            lam0 = case.initial.multipliers(case.contacts[:, 3:5])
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


def _contact_forces_N(case: BeamCase, sol: Solution) -> np.ndarray:
    """(k, 2) the walls' forces on the wire: multiplier times the unit wall normal."""
    return sol.multipliers[:, None] * case.contacts[:, 3:5]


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


@dataclass(frozen=True)
class BeamResult:
    """A solve's result as arrays (the base frame; `frame.beam_result_to_world` moves it).
    contact_*: per contact in case order, where the wire touches (s, x, y) and the wall's force
    on the wire; reaction_*: per prescribed point, the support's force on the wire; base_*: the
    clamp's; shape (n, 4) [s_mm, x_mm, y_mm, phi_rad] per node; internal (e, 4) [s_mid_mm,
    axial_N, shear_N, moment_Nmm] per element; stress_MPa (n, 2) [s_mm, MPa]: the bending
    stress per node, |M| (d/2) / I with |M| the largest adjacent element end moment and
    I = pi d^4 / 64; max_stress_MPa its maximum, at max_stress_s_mm."""

    contact_s_mm: np.ndarray
    contact_xy_mm: np.ndarray
    contact_f_N: np.ndarray
    reaction_s_mm: np.ndarray
    reaction_f_N: np.ndarray
    base_f_N: np.ndarray
    base_m_Nmm: float
    shape: np.ndarray
    internal: np.ndarray
    stress_MPa: np.ndarray
    max_stress_MPa: float
    max_stress_s_mm: float
    strain_energy_Nmm: float
    iterations: int
    seconds: float

    def warm_start(self) -> WarmStart:
        """This solution as the start of a later solve (its shape and contact forces)."""
        return WarmStart(self.shape, self.contact_f_N)

    def to_dict(self) -> dict[str, Any]:
        """The contract's result layout (solve_case)."""
        reactions = []
        for s, (fx, fy) in zip(self.reaction_s_mm.tolist(), self.reaction_f_N.tolist(),
                               strict=True):
            reactions.append({"s_mm": s, "fx_N": fx, "fy_N": fy, "f_N": math.hypot(fx, fy)})
        contact_forces = []
        for s, (x, y), (fx, fy) in zip(self.contact_s_mm.tolist(), self.contact_xy_mm.tolist(),
                                       self.contact_f_N.tolist(), strict=True):
            contact_forces.append({"s_mm": s, "x_mm": x, "y_mm": y, "fx_N": fx, "fy_N": fy,
                                   "f_N": math.hypot(fx, fy)})
        return {
            "reactions": reactions,
            "contact_forces": contact_forces,
            "base_reaction": {"fx_N": float(self.base_f_N[0]), "fy_N": float(self.base_f_N[1]),
                              "m_Nmm": self.base_m_Nmm},
            "shape": self.shape.tolist(),
            "internal": self.internal.tolist(),
            "max_stress_MPa": self.max_stress_MPa,
            "max_stress_s_mm": self.max_stress_s_mm,
            "strain_energy_Nmm": self.strain_energy_Nmm,
            "iterations": self.iterations,
            "converged": True,
            "seconds": self.seconds,
        }


def beam_result(case: BeamCase, model: BeamModel, sol: Solution, seconds: float) -> BeamResult:
    """The typed result of a solution, in the base frame."""
    support = sol.support_force
    pins = np.array([model.node_index(s) for s in case.prescribed[:, 0]], dtype=int)
    el = sol.elements
    n = model.n_nodes
    m_start, m_end = el.moment_Nmm[:, 0], el.moment_Nmm[:, 1]
    internal = np.empty((n - 1, 4))
    internal[:, 0] = 0.5 * (model.s_mm[:-1] + model.s_mm[1:])
    internal[:, 1] = el.axial_N
    internal[:, 2] = (m_start - m_end) / el.chord_mm
    internal[:, 3] = 0.5 * (m_start + m_end)
    # per node the larger end moment of its elements (the base and the tip have one each)
    node_moment = np.empty(n)
    node_moment[0] = abs(m_start[0])
    node_moment[-1] = abs(m_end[-1])
    np.maximum(np.abs(m_start[1:]), np.abs(m_end[:-1]), out=node_moment[1:-1])
    j_max = int(np.argmax(node_moment))
    inertia = math.pi * case.diameter_mm**4 / 64.0
    stress = np.empty((n, 2))
    stress[:, 0] = model.s_mm
    stress[:, 1] = node_moment * case.diameter_mm / 2.0 / inertia
    shape = np.empty((n, 4))
    shape[:, 0] = model.s_mm
    shape[:, 1:3] = sol.xy
    shape[:, 3] = sol.psi
    return BeamResult(
        contact_s_mm=sol.contact_terms.s_mm.copy(),
        contact_xy_mm=sol.contact_terms.xy_mm.reshape(-1, 2).copy(),
        contact_f_N=_contact_forces_N(case, sol),
        reaction_s_mm=case.prescribed[:, 0].copy(),
        reaction_f_N=support.reshape(-1, 3)[pins, :2],
        base_f_N=support[:2].copy(),
        base_m_Nmm=float(support[2]),
        shape=shape,
        internal=internal,
        stress_MPa=stress,
        max_stress_MPa=float(stress[j_max, 1]),
        max_stress_s_mm=float(model.s_mm[j_max]),
        strain_energy_Nmm=float(el.energy_Nmm.sum()),
        iterations=int(sol.iterations),
        seconds=seconds,
    )


def result_dict(case: BeamCase, model: BeamModel, sol: Solution, seconds: float
                ) -> dict[str, Any]:
    """The contract's result layout, in the base frame."""
    return beam_result(case, model, sol, seconds).to_dict()


def solve_beam(case: BeamCase) -> BeamResult:
    """Solve a validated case (solve_parsed) into a typed result: the path of callers that
    build the BeamCase themselves (the inverse), with no dict on either side."""
    t0 = time.perf_counter()
    model, sol = solve_parsed(case)
    return beam_result(case, model, sol, time.perf_counter() - t0)


def resolve_near(case: BeamCase, result: BeamResult, variants: list[BeamCase],
                 settings: NewtonSettings | None = None) -> list[np.ndarray | None]:
    """The forces of cases that differ a little from `case` (walls moved or turned, pinned
    points moved), from `result` (the solution of `case`) on its mesh: per variant (k, 2),
    the walls' forces on the wire (in case order) then the supports' at the prescribed
    points, or None where a variant does not converge. For sensitivities: with no prescribed
    points, one Newton step from the solution (the first-order response, one element
    evaluation for all); else each variant solved warm, a few iterations."""
    model = model_on_nodes(case, result.shape[:, 0])
    xy, psi = result.shape[:, 1:3].copy(), result.shape[:, 3].copy()
    if not len(case.prescribed):
        solver = NewtonSolver(problem_for(case, model), settings)
        lam = np.einsum("ij,ij->i", result.contact_f_N, case.contacts[:, 3:5])
        out: list[np.ndarray | None] = []
        for variant in variants:
            try:
                lam_v = solver.linear_multipliers(xy, psi, lam, result.contact_s_mm,
                                                  walls_of(variant))
            except ConvergenceError:
                out.append(None)
                continue
            out.append(lam_v[:, None] * variant.contacts[:, 3:5])
        return out
    pins = np.array([model.node_index(s) for s in case.prescribed[:, 0]], dtype=int)
    solved: list[np.ndarray | None] = []
    for variant in variants:
        problem = problem_for(variant, model)
        lam0 = np.einsum("ij,ij->i", result.contact_f_N, variant.contacts[:, 3:5])
        try:
            sol = NewtonSolver(problem, settings).solve(xy, psi, lam0)
        except ConvergenceError:
            solved.append(None)
            continue
        walls = sol.multipliers[:, None] * variant.contacts[:, 3:5]
        solved.append(np.vstack([walls, sol.support_force.reshape(-1, 3)[pins, :2]]))
    return solved


def solve_case(case: dict[str, Any]) -> dict[str, Any]:
    """Solve a beam case (forward loads, pinned points, wall contacts); see the README contract.

    Raises CaseError for a case that does not match the schema and ConvergenceError when no
    equilibrium is found; never returns a partial or NaN result.
    """
    t0 = time.perf_counter()
    result = solve_beam(parse_case(case)).to_dict()
    result["seconds"] = time.perf_counter() - t0
    return result

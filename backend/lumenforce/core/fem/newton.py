"""Newton-Raphson with load/displacement increments and automatic step cutting.

The model (elements, contacts) only supplies residuals and tangents; this module owns the
iteration. Every increment t in (0, 1] scales the loads, and moves the pinned points and the
contact gaps linearly from where they were at the start to their targets. A full step is tried
first; an increment that diverges is halved and retried from the last converged state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ...errors import ConvergenceError
from .assembly import HALF_BAND, BandedAssembler
from .contact import ContactSet, ContactTerms, WallContact, contact_terms
from .element import ElementState, element_state, element_tangent
from .kernels import beam_system, contact_system
from .mesh import BeamModel

MAX_ROTATION_STEP_RAD = 0.6
_SIX = np.arange(6)[None, :]
_NONE = np.zeros(0)


@dataclass(frozen=True)
class Problem:
    """Loads and constraints of one solve, in the base frame."""

    model: BeamModel
    load_vector: np.ndarray  # (3n,) nodal loads [fx, fy, m] per node
    pinned_nodes: np.ndarray  # (k,)
    pinned_xy_mm: np.ndarray  # (k, 2)
    contacts: tuple[WallContact, ...]


@dataclass
class NewtonSettings:
    max_iterations: int = 25
    residual_rtol: float = 1e-8
    increment_rtol: float = 1e-8
    min_step: float = 1.0 / 1024
    max_total_iterations: int = 400
    kernels: str = "compiled"  # "compiled" (kernels.py) or "numpy" (the reference)


@dataclass
class Solution:
    xy: np.ndarray
    psi: np.ndarray
    multipliers: np.ndarray
    contact_terms: ContactTerms
    elements: ElementState
    support_force: np.ndarray  # (3n,) force the supports apply on the wire (nonzero at fixed DOFs)
    iterations: int
    steps: int
    residual_history: list[float] = field(default_factory=list)


def fixed_dofs(problem: Problem) -> np.ndarray:
    pinned = np.concatenate([3 * problem.pinned_nodes, 3 * problem.pinned_nodes + 1])
    return np.unique(np.concatenate([[0, 1, 2], pinned])).astype(int)


@lru_cache(maxsize=64)
def _assembler(n_nodes: int, fixed: tuple[int, ...]) -> BandedAssembler:
    return BandedAssembler(n_nodes, np.array(fixed, dtype=int))


def element_system(model: BeamModel, xy: np.ndarray, psi: np.ndarray, asm: BandedAssembler,
                   compiled: bool = True) -> tuple[ElementState, np.ndarray, np.ndarray | None]:
    """The elements' state, their internal forces assembled (3n,) and, with the compiled
    kernels, their tangent assembled into the lower band (6, 3n) in the same pass (None with
    the numpy reference: asm.band(element_tangent(...)) when it is needed)."""
    if not compiled:
        el = element_state(model, xy, psi)
        return el, asm.vector(el.force), None
    n_el = model.n_elements
    residual, band = np.empty(asm.n_dofs), np.empty((HALF_BAND + 1, asm.n_dofs))
    force, moments = np.empty((n_el, 6)), np.empty((n_el, 2))
    axial, chord, energy = np.empty(n_el), np.empty(n_el), np.empty(n_el)
    beam_system(xy, psi, model.theta0_rad, model.arc_rest_mm, model.ea_N,
                model.bending_stiffness, residual, band, force, axial, moments, chord, energy)
    return ElementState(force, axial, moments, chord, energy, _NONE, _NONE, ()), residual, band


class _Diverged(Exception):
    pass


def _chain_update(xy: np.ndarray, dxy: np.ndarray) -> np.ndarray:
    """Move the nodes by dxy, applied as a change of each element's chord length and angle.

    To first order this is xy + dxy (so Newton stays quadratic), but a large rotation no longer
    stretches the chords: a nearly inextensible wire otherwise meets enormous axial residuals
    after every big rotation step and Newton oscillates.
    """
    d = xy[1:] - xy[:-1]
    dd = dxy[1:] - dxy[:-1]
    length = np.hypot(d[:, 0], d[:, 1])
    c, s = d[:, 0] / length, d[:, 1] / length
    new_length = length + c * dd[:, 0] + s * dd[:, 1]
    new_angle = np.arctan2(s, c) + (c * dd[:, 1] - s * dd[:, 0]) / length
    chords = new_length[:, None] * np.column_stack([np.cos(new_angle), np.sin(new_angle)])
    out = np.empty_like(xy)
    out[0] = xy[0] + dxy[0]
    out[1:] = out[0] + np.cumsum(chords, axis=0)
    return out


class NewtonSolver:
    """Solves one Problem from a start state; reusable for the whole increment sequence."""

    def __init__(self, problem: Problem, settings: NewtonSettings | None = None) -> None:
        self.problem = problem
        self.settings = settings or NewtonSettings()
        self.fixed = fixed_dofs(problem)
        self.assembler = _assembler(problem.model.n_nodes, tuple(self.fixed.tolist()))
        self.contacts = ContactSet.of(problem.contacts)
        self._contact_cols = np.arange(len(problem.contacts))[:, None]
        self.has_loads = bool(np.any(problem.load_vector))
        self.load_max = float(np.abs(problem.load_vector).max())
        # where each pinned coordinate sits among the fixed DOFs (in pinned_xy_mm.ravel() order)
        pinned_dofs = (3 * problem.pinned_nodes[:, None] + np.arange(2)[None, :]).ravel()
        self._pin_slots = np.searchsorted(self.fixed, pinned_dofs)
        # round-off floor of the internal forces: strains are differences of O(L) coordinates
        model = problem.model
        self.force_floor = 16 * np.finfo(float).eps * float(model.ea_N.max()) * max(
            1.0, model.length_mm / float(model.arc0_mm.min()))
        self.history: list[float] = []
        self.iterations = 0
        if self.settings.kernels not in ("compiled", "numpy"):
            raise ValueError(f"kernels must be 'compiled' or 'numpy', got "
                             f"{self.settings.kernels!r}")
        self.compiled = self.settings.kernels == "compiled"
        self._contact_sliding = ~self.contacts.held
        self._no_sliding = np.zeros(len(self.contacts), dtype=bool)
        self._linear_cache: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def solve(self, xy: np.ndarray, psi: np.ndarray, multipliers: np.ndarray,
              increments: int | None = None) -> Solution:
        """Equilibrium from a start state, by increments from it to the full loads/targets:
        adaptive (full step first, halved on divergence), or `increments` equal ones."""
        p = self.problem
        xy0, psi0 = xy.copy(), psi.copy()
        pinned_start = xy0[p.pinned_nodes].copy()
        s_contact = self.contacts.s_guess_mm
        gap_start: np.ndarray | None = None  # needed only once an increment is cut
        state = (xy0, psi0, np.asarray(multipliers, float).copy(), s_contact)
        t, dt, steps = 0.0, 1.0 if increments is None else 1.0 / increments, 0
        while t < 1.0 - 1e-12:
            t_try = min(1.0, t + dt)
            pinned_target = pinned_start + t_try * (p.pinned_xy_mm - pinned_start)
            if t_try < 1.0 and gap_start is None:
                gap_start = self._terms(xy0, psi0, s_contact, slide=False).gap_mm
            gap_target = (1.0 - t_try) * gap_start if gap_start is not None else np.zeros(
                len(s_contact))
            try:
                state, used = self._iterate(state, t_try, pinned_target, gap_target)
            except _Diverged:
                if increments is not None:
                    raise ConvergenceError(f"Newton diverged in the fixed increment ending at "
                                           f"load factor {t_try:.4f}", self.history) from None
                dt *= 0.5
                if dt < self.settings.min_step:
                    raise ConvergenceError(
                        f"Newton increments diverged below step {self.settings.min_step} at "
                        f"load factor {t:.4f}", self.history) from None
                continue
            t, steps = t_try, steps + 1
            if used <= 6 and increments is None:
                dt *= 2.0
        return self._solution(state, 1.0, steps)

    def linear_multipliers(self, xy: np.ndarray, psi: np.ndarray, lam: np.ndarray,
                           s_contact: np.ndarray, walls: tuple[WallContact, ...]) -> np.ndarray:
        """The contact multipliers one Newton step from an equilibrium (xy, psi, lam) of this
        problem with its walls replaced by `walls` (as many, moved or turned a little): the
        first-order response of the contact forces to the walls' geometry. The elements'
        tangent is evaluated once per state and reused for every call at it."""
        cached = self._linear_cache
        if cached is None or cached[0] is not xy or cached[1] is not psi:
            el, residual, band = self._elements(xy, psi)
            if band is None:
                band = self.assembler.band(element_tangent(self.problem.model, el))
            if self.has_loads:
                residual = residual - self.problem.load_vector
            self._linear_cache = cached = (xy, psi, residual, band)
        unbalance, band = cached[2], cached[3].copy()
        contacts = ContactSet.of(walls)
        terms = self._terms(xy, psi, s_contact, contacts=contacts)
        n_c = len(lam)
        grads = np.zeros((self.assembler.n_dofs, n_c))
        grads[terms.dofs, self._contact_cols] = terms.gradient
        self.assembler.add_diagonal(band, terms.dofs[:, [2, 5]].ravel(),
                                    (-lam[:, None] * terms.hessian_rot).ravel())
        try:
            _, lam_new = self._linear_step(band, unbalance.copy(), np.zeros(len(self.fixed)),
                                           grads, terms, lam, -terms.gap_mm)
        except _Diverged:
            raise ConvergenceError("the linearised contact system is singular",
                                   self.history) from None
        return np.asarray(lam_new)

    def _terms(self, xy, psi, s_contact, slide: bool = True,
               contacts: ContactSet | None = None) -> ContactTerms:
        """Contact terms (of `contacts`, default the problem's); with slide, each material
        point first moves to the wire's closest point to its wall point (a fixed-point update
        inside Newton)."""
        model = self.problem.model
        contacts = self.contacts if contacts is None else contacts
        if not self.compiled:
            return contact_terms(model, xy, psi, contacts, s_contact, slide)
        k = len(contacts)
        gap, element, s_mm, slope = np.empty(k), np.empty(k, np.int64), np.empty(k), np.empty(k)
        gradient, slide_rows, shift = np.empty((k, 6)), np.empty((k, 6)), np.empty((k, 6))
        hessian, points = np.empty((k, 2)), np.empty((k, 2))
        contact_system(model.s_mm, model.arc0_mm, xy, psi, contacts.normals, contacts.points_mm,
                       np.asarray(s_contact, dtype=float),
                       self._contact_sliding if slide else self._no_sliding, 8, gap, element,
                       gradient, hessian, s_mm, points, slide_rows, shift, slope)
        return ContactTerms(gap, 3 * element[:, None] + _SIX, gradient, hessian, s_mm, points,
                            slide_rows, shift, slope)

    def _elements(self, xy: np.ndarray, psi: np.ndarray
                  ) -> tuple[ElementState, np.ndarray, np.ndarray | None]:
        return element_system(self.problem.model, xy, psi, self.assembler, self.compiled)

    def _iterate(self, state, t, pinned_target, gap_target):
        p, cfg, asm = self.problem, self.settings, self.assembler
        xy, psi, lam, s_contact = state
        xy, psi, lam = xy.copy(), psi.copy(), lam.copy()
        fixed = self.fixed
        scale_u = p.model.length_mm
        last_increment = np.inf
        n_c = len(lam)
        loads = t * p.load_vector if self.has_loads else None
        fixed_target = np.zeros(len(fixed))
        fixed_target[self._pin_slots] = pinned_target.ravel()
        rtol_u = cfg.increment_rtol * scale_u
        for it in range(1, cfg.max_iterations + 1):
            self.iterations += 1
            if self.iterations > cfg.max_total_iterations:
                raise ConvergenceError("Newton iteration budget exhausted", self.history)
            el, residual, band = self._elements(xy, psi)
            if loads is not None:
                residual -= loads
            unbalance = residual.copy()  # without the contact forces
            if n_c:
                terms = self._terms(xy, psi, s_contact)
                s_contact = terms.s_mm
                grads = np.zeros((asm.n_dofs, n_c))
                grads[terms.dofs, self._contact_cols] = terms.gradient
                residual -= grads @ lam
                g_norm = float(np.abs(terms.gap_mm - gap_target).max())
            else:
                terms, grads, g_norm = None, None, 0.0
            support = residual[fixed]
            residual[fixed] = 0.0
            r_norm = float(np.abs(residual).max())
            force_scale = max(1e-3, self.load_max * t, float(np.abs(support).max()),
                              float(np.abs(lam).max()) if n_c else 0.0)
            current_fixed = np.column_stack([xy, psi]).ravel()[fixed]
            pin_norm = float(np.abs(fixed_target - current_fixed).max())
            self.history.append(r_norm)
            if not math.isfinite(r_norm) or r_norm > 1e12 * force_scale:
                raise _Diverged
            if (r_norm <= cfg.residual_rtol * force_scale + self.force_floor
                    and g_norm <= rtol_u and pin_norm <= rtol_u
                    and last_increment <= 1e3 * rtol_u):
                residual[fixed] = support
                self._last = (el, terms, residual)
                return (xy, psi, lam, s_contact), it
            if band is None:
                band = asm.band(element_tangent(p.model, el))
            if n_c:
                asm.add_diagonal(band, terms.dofs[:, [2, 5]].ravel(),
                                 (-lam[:, None] * terms.hessian_rot).ravel())
                gap_change = gap_target - terms.gap_mm
            else:
                gap_change = None
            delta, lam_new = self._linear_step(band, unbalance, fixed_target - current_fixed,
                                               grads, terms, lam, gap_change)
            delta_rot = delta[2::3]
            d_rot = float(np.abs(delta_rot).max())
            if not math.isfinite(d_rot) or not math.isfinite(float(delta.sum())):
                raise _Diverged
            if d_rot > MAX_ROTATION_STEP_RAD:
                factor = MAX_ROTATION_STEP_RAD / d_rot
                delta *= factor
                lam = lam + factor * (lam_new - lam)
            else:
                lam = lam_new
            xy = _chain_update(xy, delta.reshape(-1, 3)[:, :2])
            psi = psi + delta_rot
            last_increment = float(np.abs(delta).max())
        raise _Diverged

    def _linear_step(self, band, unbalance, fixed_jump, grads, terms, lam, gap_change):
        """Newton increment and new multipliers from the bordered system

            A du + sum_k lam_k f_k mu_k - G lam_new = -unbalance   (f_k: force shift)
            mu_k = a_k . du                                         (a_k: slide; d xi = -mu)
            (G_k - slope_k a_k) . du = gap_change_k
        by one banded solve with 1 + 2k right-hand sides and a 2k x 2k dense system."""
        asm = self.assembler
        n_c = len(lam)
        rhs = np.empty((asm.n_dofs, 1 + 2 * n_c), order="F")
        np.negative(unbalance, out=rhs[:, 0])
        if n_c:
            rhs[:, 1:1 + n_c] = grads
            shift = np.zeros((asm.n_dofs, n_c))
            shift[terms.dofs, np.arange(n_c)[:, None]] = lam[:, None] * terms.force_shift
            rhs[:, 1 + n_c:] = shift
        try:
            sol = asm.solve(band, rhs, fixed_jump, compiled=self.compiled)
        except ConvergenceError:
            raise _Diverged from None
        y0 = sol[:, 0]
        if not n_c:
            return y0, lam
        y_g, y_f = sol[:, 1:1 + n_c], sol[:, 1 + n_c:]
        slide = np.zeros((n_c, asm.n_dofs))
        slide[np.arange(n_c)[:, None], terms.dofs] = terms.slide
        rows = grads.T - terms.normal_slope[:, None] * slide
        system = np.empty((2 * n_c, 2 * n_c))
        system[:n_c, :n_c] = -(slide @ y_g)
        system[:n_c, n_c:] = slide @ y_f
        system[:n_c, n_c:].flat[:: n_c + 1] += 1.0
        system[n_c:, :n_c] = rows @ y_g
        system[n_c:, n_c:] = -(rows @ y_f)
        right = np.concatenate([slide @ y0, gap_change - rows @ y0])
        try:
            lam_mu = np.linalg.solve(system, right)
        except np.linalg.LinAlgError:
            raise _Diverged from None
        lam_new, mu = lam_mu[:n_c], lam_mu[n_c:]
        return y0 + y_g @ lam_new - y_f @ mu, lam_new

    def _solution(self, state, t, steps) -> Solution:
        asm = self.assembler
        xy, psi, lam, s_contact = state
        el, terms, residual = self._last
        if terms is None:  # no contacts: an empty set of terms
            terms = self._terms(xy, psi, s_contact)
        support = residual.copy()
        support[asm.free_mask] = 0.0
        return Solution(xy, psi, lam, terms, el, support, self.iterations, steps, self.history)

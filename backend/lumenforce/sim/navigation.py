"""Quasi-static guidewire navigation in a phantom: the digital twin's physics.

The wire is the solver's corotational beam (same element, EI profile and rest curvature), the
part beyond the access point, clamped there along the access direction, as long as the robot
has inserted. Walls are unilateral: a stiff penalty on penetration of the wire's surface
(nodes and three points inside every element) with regularised Coulomb friction against the
slip of each material point since the previous step. Rotating the wire turns its angled tip
out of the plane: its in-plane rest curvature is kappa0 * cos(rotation).

Frames: the simulator works in the access frame (origin at the access point, x along the
access direction) and reports in the phantom's (image) mm frame, x right, y down.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

from ..core.fem.assembly import BandedAssembler
from ..core.fem.element import element_state, element_tangent
from ..core.fem.frame import BaseFrame
from ..core.fem.kernels import warm_up as fem_warm_up
from ..core.fem.mesh import BeamModel, build_model
from ..core.fem.newton import element_system
from ..core.fem.profile import ArcProfile
from ..core.fem.start import hermite_resample
from ..core.profiles import rotated_material
from ..errors import LumenForceError
from .distance_grid import DistanceGrid, phantom_grid
from .phantom import Phantom, closed_ends
from .wall_kernel import FRACTIONS, contact_points, wall_system
from .wall_kernel import warm_up as wall_warm_up

# the wire's residual (3n,), the wall force on its contact points (k, 2) and a callable giving
# the tangent's lower band (6, 3n)
System = tuple[np.ndarray, np.ndarray, Callable[[], np.ndarray]]


class SimulationError(LumenForceError):
    """The simulator cannot take the requested step (it names why)."""


@dataclass(frozen=True)
class NavigationSettings:
    """mu: Coulomb friction coefficient (hydrophilic wire ~0.05); penalty_n_mm: wall stiffness
    (N/mm: 0.5 N penetrates 0.005 mm) smoothed over onset_mm; slip_mm: friction
    regularisation; element_mm: mesh size; substep_mm: largest insertion per equilibrium;
    relax_n_mm, relax_steps: the viscous pull (N/mm per node) and the step budget of the walk
    past a limit point, where Newton alone finds no nearby equilibrium; kernels: the compiled
    elements and wall contact or the numpy reference they are tested against. They round
    differently, and a scripted cannulation's path is sensitive to that (trial.RECORDED_KERNELS)."""

    mu: float = 0.05
    penalty_n_mm: float = 100.0
    onset_mm: float = 0.01
    slip_mm: float = 0.02
    element_mm: float = 2.5
    substep_mm: float = 0.5
    max_iterations: int = 60
    tolerance_n: float = 1e-5
    relax_n_mm: float = 0.2
    relax_steps: int = 60
    kernels: str = "compiled"  # "compiled" (wall_kernel + the solver's) or "numpy" (reference)


@dataclass
class WireState:
    """An equilibrium: insertion and rotation, node arc lengths, positions and angles (access
    frame), and per contact point the force of the wall on the wire (access frame)."""

    insertion_mm: float
    rotation_deg: float
    s_mm: np.ndarray
    xy: np.ndarray
    psi: np.ndarray
    point_s_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    point_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    point_force_N: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    point_normal: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    iterations: int = 0


DEAD_END_MARGIN_MM = 1.0  # the tip this close to a closed end's cap counts as against it
_FRACTIONS = tuple(float(w) for w in FRACTIONS)  # contact points inside each element


@cache
def _warm_up_kernels() -> None:
    """Compile the compiled kernels, or load them from numba's on-disk cache, once a process."""
    fem_warm_up()
    wall_warm_up()


def _contact_points(nodes: np.ndarray) -> np.ndarray:
    """Nodes, then the points at each fraction of every element (a convex wall corner between
    two points would otherwise poke into the wire)."""
    a, b = nodes[:-1], nodes[1:]
    return np.vstack([nodes, *[(1 - w) * a + w * b for w in _FRACTIONS]])


def _to_nodes(force: np.ndarray, n: int) -> np.ndarray:
    """Point forces (k, 2) as nodal forces (n, 2), linear shares per element."""
    node = force[:n].copy()
    for k, w in enumerate(_FRACTIONS):
        block = force[n + k * (n - 1): n + (k + 1) * (n - 1)]
        node[:-1] += (1 - w) * block
        node[1:] += w * block
    return node


class GuidewireSimulator:
    """Pushes and turns a guidewire into a phantom, one quasi-static equilibrium per step."""

    def __init__(self, phantom: Phantom, material: dict[str, Any],
                 settings: NavigationSettings | None = None,
                 grid: DistanceGrid | None = None) -> None:
        self.phantom = phantom
        self.material = material
        self.settings = settings or NavigationSettings()
        if self.settings.kernels not in ("compiled", "numpy"):
            raise ValueError(f"kernels must be 'compiled' or 'numpy', got "
                             f"{self.settings.kernels!r}")
        if self.settings.kernels == "compiled":
            _warm_up_kernels()  # here, not in the first step the robot asks for
        self.radius_mm = 0.5 * float(material.get("diameter_mm", 0.89))
        direction = np.asarray(phantom.access_direction, dtype=float)
        access = np.asarray(phantom.access_point_mm, dtype=float)
        self.frame = BaseFrame((float(access[0]), float(access[1])),
                               math.atan2(direction[1], direction[0]))
        self.grid = grid or phantom_grid(phantom)
        self._distance = self.grid.query
        ea = material.get("ea_N")
        self.ea_N = float(ea) if ea is not None else 4.0e4 * math.pi * (2 * self.radius_mm)**2 / 4
        kga = material.get("kga_N")
        self.kga_N = None if kga is None else float(kga)
        self.state = WireState(0.0, 0.0, np.zeros(1), np.zeros((1, 2)), np.zeros(1))
        self._ends = closed_ends(phantom)

    # --- geometry ---------------------------------------------------------------------------
    def _model(self, length_mm: float, rotation_deg: float) -> BeamModel:
        n_el = max(2, math.ceil(length_mm / self.settings.element_mm))
        s = np.linspace(0.0, length_mm, n_el + 1)
        ei = ArcProfile.from_tip_table(np.array(self.material["ei_profile"], float), length_mm)
        table = rotated_material(self.material, rotation_deg).get("rest_curvature")
        curvature = (ArcProfile.constant(0.0, length_mm) if not table
                     else ArcProfile.from_tip_table(np.array(table, float), length_mm))
        return build_model(length_mm, s, ei, curvature, self.ea_N, self.kga_N)

    def _wall(self, local_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distance of the wire's surface (> 0: penetrating), outward normals and the
        distance's Hessian (the wall's curvature), all in the access frame, at points (k, 2)."""
        c, s = math.cos(self.frame.angle_rad), math.sin(self.frame.angle_rad)
        rot = np.array([[c, -s], [s, c]])  # local -> world
        world = local_xy @ rot.T + np.asarray(self.frame.origin_mm)
        sd, normal, hessian = self._distance(world)
        local_n = normal @ rot
        local_h = np.einsum("ji,kjl,lm->kim", rot, hessian, rot)
        return sd + self.radius_mm, local_n, local_h

    # --- stepping ---------------------------------------------------------------------------
    def step(self, insertion_mm: float, rotation_deg: float) -> WireState:
        """Equilibrium at a new insertion length and rotation (from the current state)."""
        if not (math.isfinite(insertion_mm) and math.isfinite(rotation_deg)):
            raise SimulationError(f"insertion {insertion_mm!r} mm / rotation {rotation_deg!r} "
                                  "deg: not finite")
        if insertion_mm < 0:
            raise SimulationError(f"insertion {insertion_mm} mm: must be >= 0")
        state = self.state
        start_mm, start_deg = state.insertion_mm, state.rotation_deg
        count = max(1, math.ceil(abs(insertion_mm - start_mm) / self.settings.substep_mm),
                    math.ceil(abs(rotation_deg - start_deg) / 10.0))
        for k in range(1, count + 1):
            length = start_mm + (insertion_mm - start_mm) * k / count
            rotation = start_deg + (rotation_deg - start_deg) * k / count
            state = self._advance(state, length, rotation, depth=0)
            if length > self.state.insertion_mm:
                self._check_dead_end(state)
            self.state = state
        return state

    def _check_dead_end(self, state: WireState) -> None:
        """Refuse a push that brings the tip against a vessel's closed end (the wire would
        only buckle behind it): the last state stays, the error says where."""
        tip = np.asarray(self.frame.point_to_world(*state.xy[-1]))
        for vessel, end, radius in self._ends:
            if np.hypot(*(tip - end)) <= radius + DEAD_END_MARGIN_MM:
                raise SimulationError(
                    f"dead end: the tip is against the closed end of the {vessel} at "
                    f"{self.state.insertion_mm:.1f} mm insertion; retract or turn the tip")

    def _advance(self, state: WireState, length: float, rotation: float, depth: int
                 ) -> WireState:
        """One substep, halved (up to 5 times) when its equilibrium is not found."""
        try:
            return self._substep(state, length, rotation)
        except SimulationError:
            if depth >= 5:
                raise
        mid_length = 0.5 * (state.insertion_mm + length)
        mid_rotation = 0.5 * (state.rotation_deg + rotation)
        half = self._advance(state, mid_length, mid_rotation, depth + 1)
        return self._advance(half, length, rotation, depth + 1)

    def _predict(self, state: WireState, model: BeamModel) -> tuple[np.ndarray, ...]:
        """Follow the leader: the new wire lies on the old one's path, advanced at the tip;
        each material point's previous position is where it was (arc length - advance)."""
        s = model.s_mm
        advance = model.length_mm - state.insertion_mm
        if len(state.s_mm) < 2:
            xy = np.column_stack([s, np.zeros_like(s)])
            psi = model.rest_angle_rad.copy()
            return xy, psi, np.column_stack([s - advance, np.zeros_like(s)])
        old = np.column_stack([state.s_mm, state.xy, state.psi])
        xy = np.empty((len(s), 2))
        psi = np.empty(len(s))
        inside = s <= state.s_mm[-1]
        xy[inside], psi[inside] = hermite_resample(old, s[inside])
        if not inside.all():  # beyond the old tip: straight on along the tip tangent
            extra = s[~inside] - state.s_mm[-1]
            tangent = np.array([math.cos(state.psi[-1]), math.sin(state.psi[-1])])
            xy[~inside] = state.xy[-1] + extra[:, None] * tangent
            psi[~inside] = state.psi[-1]
        previous = np.empty_like(xy)
        before = s - advance
        on_wire = before >= 0
        previous[on_wire], _ = hermite_resample(old, np.clip(before[on_wire], 0, old[-1, 0]))
        previous[~on_wire] = np.column_stack([before[~on_wire], np.zeros((~on_wire).sum())])
        return xy, psi, previous

    def _substep(self, state: WireState, length: float, rotation: float) -> WireState:
        if length <= 1e-6:
            return WireState(0.0, rotation, np.zeros(1), np.zeros((1, 2)), np.zeros(1))
        model = self._model(length, rotation)
        xy, psi, previous = self._predict(state, model)
        prev_points = _contact_points(previous)
        try:
            xy, psi, force, iterations = self._equilibrium(model, xy, psi, prev_points)
        except SimulationError:
            xy, psi, force, iterations = self._relax(model, xy, psi, prev_points)
        points = _contact_points(xy)
        _, normals, _ = self._wall(points)
        active = np.abs(force).sum(axis=1) > 0
        s_points = _contact_points(model.s_mm[:, None])[:, 0]
        return WireState(length, rotation, model.s_mm.copy(), xy, psi, s_points[active],
                         points[active], force[active], normals[active], iterations)

    def _relax(self, model: BeamModel, xy: np.ndarray, psi: np.ndarray,
               prev_points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Equilibrium past a limit point (the wire snaps through, or buckles and slides on):
        proximal steps, each an equilibrium with a viscous pull to the previous iterate, walk
        the wire down its energy to the nearest stable state; the last, undamped solve makes
        it an equilibrium with no viscous force left. The pull softens when the walk stalls
        short of an equilibrium and stiffens when a step fails."""
        cfg = self.settings
        total, viscosity = 0, cfg.relax_n_mm
        for _ in range(cfg.relax_steps):
            anchor = (xy.copy(), psi.copy())
            try:
                xy, psi, _, iterations = self._equilibrium(model, xy, psi, prev_points,
                                                           anchor, viscosity)
            except SimulationError:
                viscosity *= 4.0
                continue
            total += iterations
            moved = max(np.abs(xy - anchor[0]).max(), np.abs(psi - anchor[1]).max())
            if moved < 0.05:
                try:
                    xy, psi, force, iterations = self._equilibrium(model, xy, psi, prev_points)
                    return xy, psi, force, total + iterations
                except SimulationError:
                    viscosity = max(viscosity * 0.25, 1e-4)
        raise SimulationError(f"no equilibrium found at insertion {model.length_mm:.2f} mm "
                              "(the wire may be pushed into a dead end)")

    def _equilibrium(self, model: BeamModel, xy: np.ndarray, psi: np.ndarray,
                     prev_points: np.ndarray,
                     anchor: tuple[np.ndarray, np.ndarray] | None = None,
                     viscosity_n_mm: float = 0.0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Newton on the nodal balance of internal and wall forces, from (xy, psi); with an
        anchor, a viscous force viscosity_n_mm * (anchor - position) is added to every node
        (a proximal step: solvable, it moves the wire a little down its energy)."""
        cfg = self.settings
        n = model.n_nodes
        asm = BandedAssembler(n, np.array([0, 1, 2]))
        viscous = np.zeros(3 * n)
        if anchor is not None:
            viscous[0::3] = viscous[1::3] = viscosity_n_mm
            viscous[2::3] = viscosity_n_mm * cfg.element_mm**2
        system = self._system_compiled if cfg.kernels == "compiled" else self._system_numpy
        for iteration in range(1, cfg.max_iterations + 1):
            residual, force, tangent = system(model, xy, psi, prev_points, asm)
            if anchor is not None:
                offset = np.column_stack([xy - anchor[0], psi - anchor[1]]).ravel()
                residual += viscous * offset
            residual[:3] = 0.0
            if np.abs(residual).max() <= cfg.tolerance_n * max(1.0, np.abs(force).max()) + 1e-9:
                return xy, psi, force, iteration
            band = tangent()
            band[0] += viscous
            rhs = np.asfortranarray(-residual[:, None])
            delta = asm.solve(band, rhs, np.zeros(3), compiled=cfg.kernels == "compiled")[:, 0]
            if not np.all(np.isfinite(delta)):
                raise SimulationError(f"equilibrium at insertion {model.length_mm:.2f} mm "
                                      "diverged")
            scale = min(1.0, 0.3 / max(np.abs(delta[2::3]).max(), 1e-12),
                        1.0 / max(np.abs(delta).max(), 1e-12))
            xy = xy + scale * delta.reshape(-1, 3)[:, :2]
            psi = psi + scale * delta[2::3]
        raise SimulationError(f"no equilibrium found at insertion {model.length_mm:.2f} mm "
                              "(the wire may be pushed into a dead end)")

    def _system_numpy(self, model: BeamModel, xy: np.ndarray, psi: np.ndarray,
                      prev_points: np.ndarray, asm: BandedAssembler) -> System:
        """The reference: the elements of core.fem.element, the wall by _contact."""
        n = model.n_nodes
        el = element_state(model, xy, psi)
        residual = asm.vector(el.force)
        force, stiffness, _ = self._contact(_contact_points(xy), prev_points)
        node_force = _to_nodes(force, n)
        residual[0::3] -= node_force[:, 0]
        residual[1::3] -= node_force[:, 1]

        def tangent() -> np.ndarray:
            band = asm.band(element_tangent(model, el))
            self._add_contact_stiffness(band, stiffness, n)
            return band
        return residual, force, tangent

    def _system_compiled(self, model: BeamModel, xy: np.ndarray, psi: np.ndarray,
                         prev_points: np.ndarray, asm: BandedAssembler) -> System:
        """The same system from the solver's compiled elements and wall_kernel, in two passes."""
        cfg, frame, grid = self.settings, self.frame, self.grid
        _, residual, band = element_system(model, xy, psi, asm, compiled=True)
        assert band is not None
        points = np.empty_like(prev_points)
        contact_points(np.ascontiguousarray(xy), points)
        force = np.empty_like(points)
        wall_system(points, prev_points, grid.stacked, float(grid.origin_mm[0]),
                    float(grid.origin_mm[1]), float(grid.step_mm), float(frame.origin_mm[0]),
                    float(frame.origin_mm[1]), math.cos(frame.angle_rad),
                    math.sin(frame.angle_rad), self.radius_mm, cfg.penalty_n_mm, cfg.onset_mm,
                    cfg.mu, cfg.slip_mm, force, residual, band)
        return residual, force, lambda: band

    def _contact(self, points: np.ndarray, previous: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Wall force on each point (k, 2), its stiffness (k, 2, 2) and outward normals."""
        cfg = self.settings
        depth, normal, curvature = self._wall(points)
        # a smoothed penalty (softplus over onset_mm): a kink at first touch would make Newton
        # chatter between touching and not touching
        z = depth / cfg.onset_mm
        soft = np.where(z > 30, z, np.log1p(np.exp(np.minimum(z, 30.0))))
        fn = cfg.penalty_n_mm * cfg.onset_mm * soft  # magnitude, pushing along -normal
        fn[z < -12] = 0.0
        slope = cfg.penalty_n_mm / (1.0 + np.exp(-np.clip(z, -50, 50)))
        slope[z < -12] = 0.0
        force = -fn[:, None] * normal
        # d(force)/dx = -(slope n n^T + fn dn/dx), and dn/dx is the distance's Hessian
        stiffness = slope[:, None, None] * (normal[:, :, None] * normal[:, None, :])
        stiffness += fn[:, None, None] * curvature
        if cfg.mu > 0:
            tangent = np.column_stack([-normal[:, 1], normal[:, 0]])
            slip = np.einsum("kj,kj->k", points - previous, tangent)
            root = np.sqrt(slip**2 + cfg.slip_mm**2)
            force += (-cfg.mu * fn * slip / root)[:, None] * tangent
            k_t = cfg.mu * fn * cfg.slip_mm**2 / root**3
            stiffness += k_t[:, None, None] * (tangent[:, :, None] * tangent[:, None, :])
        return force, stiffness, normal

    @staticmethod
    def _add_contact_stiffness(band: np.ndarray, stiffness: np.ndarray, n: int) -> None:
        """Add the contact points' 2x2 stiffness to the lower band: a point at fraction w of
        an element couples its nodes with weights (1 - w, w)."""
        node_k = stiffness[:n].copy()
        dof = 3 * np.arange(n)
        for k, w in enumerate(_FRACTIONS):
            block = stiffness[n + k * (n - 1): n + (k + 1) * (n - 1)]
            node_k[:-1] += (1 - w) ** 2 * block
            node_k[1:] += w**2 * block
            q = w * (1 - w) * block  # K[node j+1, node j]
            band[3, dof[:-1]] += q[:, 0, 0]  # (3j+3, 3j)
            band[3, dof[:-1] + 1] += q[:, 1, 1]  # (3j+4, 3j+1)
            band[4, dof[:-1]] += q[:, 1, 0]  # (3j+4, 3j)
            band[2, dof[:-1] + 1] += q[:, 0, 1]  # (3j+3, 3j+1)
        band[0, dof] += node_k[:, 0, 0]
        band[0, dof + 1] += node_k[:, 1, 1]
        band[1, dof] += node_k[:, 1, 0]

    # --- results in the phantom frame -----------------------------------------------------
    def shape_world(self, state: WireState | None = None) -> np.ndarray:
        """[s, x, y, phi] of the wire in the phantom frame."""
        st = state or self.state
        xy = np.array([self.frame.point_to_world(x, y) for x, y in st.xy])
        return np.column_stack([st.s_mm, xy, st.psi + self.frame.angle_rad])

    def resultant_on_phantom(self, state: WireState | None = None) -> np.ndarray:
        """(fx, fy, tz) of the wire on the phantom (N, N*mm about the phantom origin)."""
        st = state or self.state
        if not len(st.point_force_N):
            return np.zeros(3)
        forces = -np.array([self.frame.vector_to_world(*f) for f in st.point_force_N])
        points = np.array([self.frame.point_to_world(*p) for p in st.point_xy])
        torque = float(np.sum(points[:, 0] * forces[:, 1] - points[:, 1] * forces[:, 0]))
        return np.array([forces[:, 0].sum(), forces[:, 1].sum(), torque])

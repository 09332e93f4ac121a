"""Scripted cannulations of the arch branches: the moves an operator makes at the robot.

An operator only inserts, retracts and rotates the wire, watching the tip on the screen: the
script reads the simulated tip's vessel and its distance to the target ostium to choose the
next move, never to place the wire. Each script follows a route of legs from vessel to vessel:
it turns the angled tip for the leg, advances until the tip is in the leg's vessel (or under the
next ostium) and, when the tip drops into a wrong branch or jams, pulls back and turns again.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from ..core.profiles import get_profile
from ..errors import LumenForceError
from .navigation import GuidewireSimulator, NavigationSettings, SimulationError, WireState
from .phantom import vessels_containing, which_vessel
from .phantom_library import get_phantom

AORTA = frozenset({"descending-aorta", "arch", "ascending-aorta"})
WIRE_PROFILE = "stiff-035"
COMMITTED_MM = 12.0  # a tip this far past a wrong branch's ostium has dropped into it


class UnknownScenarioError(LumenForceError, KeyError):
    """No scenario of that name (the message lists the available ones)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True)
class Leg:
    """One leg of a route: advance with the tip turned to one of rotations_deg (tried in
    turn; 0: the tip's bend to the image right as the wire goes up, 180: to the left) until
    the tip is depth_mm (straight line) past vessel's ostium or, when near_next_mm is set,
    instead until it is that close to the next leg's ostium (where the operator turns the tip
    into it)."""

    vessel: str
    rotations_deg: tuple[float, ...]
    depth_mm: float = 15.0
    near_next_mm: float | None = None


@dataclass(frozen=True)
class Scenario:
    """A scripted cannulation: a straight push of approach_mm brings the tip to the top of the
    descending aorta, then the route's legs lead from vessel to vessel to the target (the
    last leg's vessel); routes_by_phantom: other routes for phantoms whose branches differ
    (the bovine arch's LCCA comes off the brachiocephalic trunk)."""

    name: str
    target_vessel: str
    description: str
    route: tuple[Leg, ...]
    approach_mm: float = 80.0
    phantom_name: str = "aortic-arch"
    routes_by_phantom: Mapping[str, tuple[Leg, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for route in (self.route, *self.routes_by_phantom.values()):
            if not route or route[-1].vessel != self.target_vessel:
                raise ValueError(f"scenario {self.name!r}: each route must end in "
                                 f"{self.target_vessel!r}")

    def route_for(self, phantom_name: str) -> tuple[Leg, ...]:
        """The legs to follow in the phantom called phantom_name."""
        return self.routes_by_phantom.get(phantom_name, self.route)


@dataclass
class ScenarioResult:
    """reached: the tip ended engaged in the target; waypoints: every (insertion mm,
    rotation deg) the wire was driven to, in order (one per on_step call); tip_vessel: the
    tip's vessel at the end."""

    reached: bool
    waypoints: list[tuple[float, float]]
    tip_vessel: str | None
    message: str
    state: WireState | None = field(default=None, repr=False)


SCENARIOS: Mapping[str, Scenario] = MappingProxyType({
    "lsa": Scenario(
        "lsa", "lsa",
        "Left subclavian: up the descending aorta with the tip half turned; the wire rides "
        "the outer wall of the distal arch into the first ostium it meets, the LSA's.",
        (Leg("lsa", (120.0, 90.0, 60.0), 20.0),)),
    "lcca": Scenario(
        "lcca", "lcca",
        "Left common carotid: the tip turned to the patient's right (image left) so that it "
        "passes under the LSA ostium along the arch roof; under the LCCA ostium the tip is "
        "turned back up and the wire advanced into the LCCA.",
        (Leg("arch", (180.0, 170.0), near_next_mm=8.0), Leg("lcca", (0.0, 40.0, 20.0))),
        routes_by_phantom={"bovine-arch": (Leg("bct", (180.0, 170.0), 4.0),
                                           Leg("lcca", (0.0, 30.0, 60.0)))}),
    "rcca": Scenario(
        "rcca", "rcca",
        "Right common carotid: the tip fully turned to the patient's right to pass the LSA "
        "and LCCA along the arch roof into the brachiocephalic trunk; there the tip is turned "
        "back up-right, away from the RSA, and the wire advanced into the RCCA.",
        (Leg("bct", (180.0, 170.0, 160.0), 16.0), Leg("rcca", (0.0, 30.0, 60.0)))),
    "rsa": Scenario(
        "rsa", "rsa",
        "Right subclavian: the tip fully turned to the patient's right to pass the LSA and "
        "LCCA along the arch roof into the brachiocephalic trunk, then on with the tip to the "
        "patient's right, which drops it into the RSA.",
        (Leg("bct", (180.0, 170.0, 160.0), 16.0), Leg("rsa", (180.0, 150.0), 15.0))),
})


def get_scenario(name: str) -> Scenario:
    """The scenario called name."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise UnknownScenarioError(f"unknown scenario {name!r}; available: "
                                   f"{', '.join(sorted(SCENARIOS))}") from None


class _Operator:
    """Issues small moves to the simulator and watches the tip after each."""

    def __init__(self, sim: GuidewireSimulator, insertion_step_mm: float,
                 rotation_step_deg: float, on_step: Callable[[WireState], None] | None) -> None:
        self.sim = sim
        self.d_mm, self.d_deg = insertion_step_mm, rotation_step_deg
        self.on_step = on_step
        self.waypoints: list[tuple[float, float]] = []

    @property
    def insertion(self) -> float:
        return self.sim.state.insertion_mm

    @property
    def rotation(self) -> float:
        return self.sim.state.rotation_deg

    def tip_mm(self) -> np.ndarray:
        return self.sim.shape_world()[-1, 1:3]

    def tip(self, vessel_name: str | None = None) -> tuple[str | None, float]:
        """The tip's vessel and its distance (mm) to vessel_name's ostium (0 if None)."""
        tip = self.tip_mm()
        if vessel_name is None:
            return which_vessel(self.sim.phantom, tip), 0.0
        ostium = self.sim.phantom.vessel(vessel_name).centerline_mm[0]
        return which_vessel(self.sim.phantom, tip), float(np.hypot(*(tip - ostium)))

    def _command(self, insertion_mm: float, rotation_deg: float) -> None:
        """One increment; when it jams, the part of it the wire made is recorded instead."""
        try:
            state = self.sim.step(insertion_mm, rotation_deg)
        except SimulationError:
            state = self.sim.state
            reached = (state.insertion_mm, state.rotation_deg)
            if not self.waypoints or self.waypoints[-1] != reached:
                self.waypoints.append(reached)
                if self.on_step is not None:
                    self.on_step(state)
            raise
        self.waypoints.append((insertion_mm, rotation_deg))
        if not (np.all(np.isfinite(state.xy)) and np.all(np.isfinite(state.psi))):
            raise SimulationError(f"non-finite wire shape at {insertion_mm:.1f} mm")
        if self.on_step is not None:
            self.on_step(state)

    def move(self, insertion_mm: float, rotation_deg: float) -> None:
        """Go to (insertion, rotation) in increments of at most d_mm and d_deg."""
        l0, r0 = self.insertion, self.rotation
        n = max(1, math.ceil(abs(insertion_mm - l0) / self.d_mm - 1e-9),
                math.ceil(abs(rotation_deg - r0) / self.d_deg - 1e-9))
        for k in range(1, n + 1):
            self._command(l0 + (insertion_mm - l0) * k / n, r0 + (rotation_deg - r0) * k / n)

    def advance(self, leg: Leg, allowed: frozenset[str], then: str | None,
                limit_mm: float) -> str:
        """Advance until the tip is leg.depth_mm into leg.vessel or already in the next leg's
        vessel ("reached"), leaves the route's lumen ("wrong:<vessel>") or the insertion
        reaches limit_mm ("limit")."""
        while self.insertion < limit_mm - 1e-9:
            self._command(min(self.insertion + self.d_mm, limit_mm), self.rotation)
            vessel, depth = self.tip(leg.vessel)
            if then and vessel == then:
                return "reached"
            if leg.near_next_mm is None:
                if vessel == leg.vessel and depth >= leg.depth_mm:
                    return "reached"
            elif then and self.tip(then)[1] <= leg.near_next_mm:
                return "reached"
            if vessel is None or (
                    not allowed.intersection(vessels_containing(self.sim.phantom, self.tip_mm()))
                    and self.tip(vessel)[1] >= COMMITTED_MM):
                return f"wrong:{vessel}"
        return "limit"


def default_simulator(scenario: Scenario) -> GuidewireSimulator:
    """The stiff 0.035" angled wire in the scenario's phantom, hydrophilic friction."""
    return GuidewireSimulator(get_phantom(scenario.phantom_name),
                              get_profile(WIRE_PROFILE).case_fields(),
                              NavigationSettings(mu=0.05))


def run_scenario(scenario: Scenario, simulator: GuidewireSimulator | None = None,
                 max_insertion_mm: float = 250.0,
                 on_step: Callable[[WireState], None] | None = None,
                 insertion_step_mm: float = 2.0, rotation_step_deg: float = 10.0
                 ) -> ScenarioResult:
    """Run the scenario's script on simulator (a fresh default one if None), calling
    on_step(state) after every increment; the insertion never exceeds max_insertion_mm."""
    sim = simulator or default_simulator(scenario)
    op = _Operator(sim, insertion_step_mm, rotation_step_deg, on_step)
    log: list[str] = []
    route = scenario.route_for(sim.phantom.name)
    try:  # the tip is turned before the wire enters (the approach is then a straight push)
        op.move(0.0, route[0].rotations_deg[0])
        op.move(min(scenario.approach_mm, max_insertion_mm), op.rotation)
    except SimulationError as exc:
        return ScenarioResult(False, op.waypoints, op.tip()[0], f"approach failed: {exc}",
                              sim.state)
    allowed = set(AORTA)
    for index, leg in enumerate(route):
        then = route[index + 1].vessel if index + 1 < len(route) else None
        allowed |= {leg.vessel} | ({then} if then else set())
        leg_start_mm = op.insertion
        outcome = "not tried"
        for attempt, rotation in enumerate(leg.rotations_deg):
            try:
                if attempt:  # a miss: pull back to where the leg began, turn, re-advance
                    op.move(min(op.insertion, leg_start_mm), op.rotation)
                op.move(op.insertion, rotation)
                outcome = op.advance(leg, frozenset(allowed), then, max_insertion_mm)
            except SimulationError as exc:
                outcome = f"jammed ({exc})"
            log.append(f"{leg.vessel} at {rotation:.0f} deg: {outcome}")
            if outcome == "reached":
                break
        if outcome != "reached":
            return ScenarioResult(False, op.waypoints, op.tip()[0],
                                  f"{scenario.target_vessel} not reached: " + "; ".join(log),
                                  sim.state)
    vessel, depth = op.tip(scenario.target_vessel)
    reached = vessel == scenario.target_vessel
    return ScenarioResult(reached, op.waypoints, vessel,
                          (f"tip {depth:.1f} mm into {scenario.target_vessel} at "
                           f"{op.insertion:.1f} mm, {op.rotation:.0f} deg; " if reached else
                           f"{scenario.target_vessel} not reached: ") + "; ".join(log),
                          sim.state)

"""Scripted cannulations of the arch branches: the moves an operator makes at the robot.

An operator only inserts, retracts and rotates the wire, watching the tip on the screen: the
script reads the simulated tip's vessel and its distance to the target ostium to choose the
next move, never to place the wire. Each script follows a route of legs from vessel to vessel:
it turns the angled tip for the leg, advances until the tip is in the leg's vessel (or under the
next ostium) and, when the tip drops into a wrong branch or jams, pulls back and turns again.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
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
STALL_WINDOW_MM, STALL_FRACTION = 20.0, 0.25  # the tip moving less than this share of the
# last STALL_WINDOW_MM pushed: the wire is buckling or looping, the operator stops pushing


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
                limit_mm: float, depth_mm: float, near_next_mm: float | None) -> str:
        """Advance until the tip is depth_mm into leg.vessel (or near_next_mm from the next
        leg's ostium) or already in the next leg's vessel ("reached"), leaves the route's
        lumen ("wrong:<vessel>"), stops following the wire ("stalled": the wire buckles or
        loops behind it) or the insertion reaches limit_mm ("limit")."""
        trail = [(self.insertion, self.tip_mm())]
        while self.insertion < limit_mm - 1e-9:
            self._command(min(self.insertion + self.d_mm, limit_mm), self.rotation)
            trail.append((self.insertion, self.tip_mm()))
            while len(trail) > 2 and trail[-1][0] - trail[1][0] >= STALL_WINDOW_MM:
                trail.pop(0)
            pushed = trail[-1][0] - trail[0][0]
            if pushed >= STALL_WINDOW_MM and np.hypot(*(trail[-1][1] - trail[0][1])) \
                    < STALL_FRACTION * pushed:
                return "stalled"
            vessel, depth = self.tip(leg.vessel)
            if then and vessel == then:
                return "reached"
            if near_next_mm is None:
                if vessel == leg.vessel and depth >= depth_mm:
                    return "reached"
            elif then and self.tip(then)[1] <= near_next_mm:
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


@dataclass(frozen=True)
class Attempt:
    """One try at a leg: turn the tip to rotation_deg after pulling back back_mm behind where
    the leg began, then advance until depth_mm past the leg's ostium (or near_next_mm from the
    next one)."""

    rotation_deg: float
    back_mm: float
    depth_mm: float
    near_next_mm: float | None


FAN_DEG = (15.0, 30.0)  # after the leg's own orientations: these either side of its first
BACK_MM = 20.0  # a second round pulls back this much further (another friction history)
HANDOVER_FACTORS = (1.6, 0.6)  # an intermediate leg also hands over later, then earlier


def _distinct(rotations_deg: Iterable[float]) -> list[float]:
    """The rotations in order, without those giving the same in-plane tip as an earlier one
    (the angled tip's in-plane bend goes with cos(rotation))."""
    kept: list[float] = []
    for rotation in rotations_deg:
        if all(abs(math.cos(math.radians(rotation)) - math.cos(math.radians(k))) > 1e-3
               for k in kept):
            kept.append(rotation)
    return kept


def leg_attempts(leg: Leg, last: bool) -> list[Attempt]:
    """The tries at leg an operator makes, in order: each of its orientations; then its
    first one and the ones FAN_DEG either side of it (in 0..180 deg), pulled back BACK_MM
    further; for an intermediate leg also handing over later or earlier (HANDOVER_FACTORS).
    The last leg's depth is the target and stays."""
    own = _distinct(leg.rotations_deg)
    fan = _distinct((*own, *(min(max(own[0] + sign * d, 0.0), 180.0)
                             for d in FAN_DEG for sign in (1, -1))))[len(own):]
    attempts = [Attempt(r, 0.0, leg.depth_mm, leg.near_next_mm) for r in own]
    attempts += [Attempt(r, BACK_MM, leg.depth_mm, leg.near_next_mm) for r in (own[0], *fan)]
    if not last:
        attempts += [Attempt(own[0], 0.0, leg.depth_mm * factor,
                             None if leg.near_next_mm is None else leg.near_next_mm * factor)
                     for factor in HANDOVER_FACTORS]
    return attempts


def run_scenario(scenario: Scenario, simulator: GuidewireSimulator | None = None,
                 max_insertion_mm: float = 250.0,
                 on_step: Callable[[WireState], None] | None = None,
                 insertion_step_mm: float = 2.0, rotation_step_deg: float = 10.0,
                 max_attempts: int = 40) -> ScenarioResult:
    """Run the scenario's script on simulator (a fresh default one if None), calling
    on_step(state) after every increment; the insertion never exceeds max_insertion_mm.

    Closed loop: each leg is tried as `leg_attempts` says until the tip is where the leg
    leads; when a leg has no tries left the script goes back to the previous leg's next try
    (the operator pulls back further and starts over from there). At most max_attempts
    tries in all: the result then says what was tried."""
    if max_attempts < 1:
        raise ValueError(f"max_attempts: {max_attempts} must be >= 1")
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
    plans = [leg_attempts(leg, index == len(route) - 1) for index, leg in enumerate(route)]
    allowed = [AORTA | {leg.vessel for leg in route[:index + 2]} for index in range(len(route))]
    starts = [op.insertion] + [0.0] * (len(route) - 1)  # insertion where each leg began
    tried = [0] * len(route)
    index = attempts = 0
    while index < len(route):
        if tried[index] >= len(plans[index]) or attempts >= max_attempts:
            if index == 0 or attempts >= max_attempts:
                return ScenarioResult(False, op.waypoints, op.tip()[0],
                                      f"{scenario.target_vessel} not reached after {attempts} "
                                      f"tries: " + "; ".join(log), sim.state)
            tried[index] = 0
            index -= 1  # this leg cannot be done from here: the previous one tries again
            continue
        leg, plan = route[index], plans[index][tried[index]]
        tried[index] += 1
        attempts += 1
        then = route[index + 1].vessel if index + 1 < len(route) else None
        try:
            back_to = max(0.0, starts[index] - plan.back_mm)
            if op.insertion > back_to + 1e-9:
                op.move(back_to, op.rotation)
            op.move(op.insertion, plan.rotation_deg)
            outcome = op.advance(leg, allowed[index], then, max_insertion_mm,
                                 plan.depth_mm, plan.near_next_mm)
        except SimulationError as exc:
            outcome = f"jammed ({exc})"
        back = f", {plan.back_mm:.0f} mm further back" if plan.back_mm else ""
        log.append(f"{leg.vessel} at {plan.rotation_deg:.0f} deg{back}: {outcome}")
        if outcome == "reached":
            index += 1
            if index < len(route):
                starts[index], tried[index] = op.insertion, 0
    vessel, depth = op.tip(scenario.target_vessel)
    reached = vessel == scenario.target_vessel
    return ScenarioResult(reached, op.waypoints, vessel,
                          (f"tip {depth:.1f} mm into {scenario.target_vessel} at "
                           f"{op.insertion:.1f} mm, {op.rotation:.0f} deg; " if reached else
                           f"{scenario.target_vessel} not reached: ") + "; ".join(log),
                          sim.state)

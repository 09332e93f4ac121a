"""Scripted cannulations: every script reaches its target branch in every phantom with finite
shapes and small increments; a script that cannot says so."""

import numpy as np
import pytest

from lumenforce.sim.navigation import WireState
from lumenforce.sim.phantom import which_vessel
from lumenforce.sim.phantom_library import PHANTOMS, get_phantom
from lumenforce.sim.scenarios import (
    SCENARIOS,
    Leg,
    Scenario,
    UnknownScenarioError,
    get_scenario,
    leg_attempts,
    run_scenario,
)


@pytest.mark.parametrize("phantom_name", sorted(PHANTOMS))
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_each_script_reaches_its_target_in_each_phantom(name, phantom_name, scripted_runs):
    # the script ran on the physics (GuidewireSimulator, the stiff wire, mu 0.05) in a
    # background process started with the session (tests/sim/background_runs.py)
    scenario = get_scenario(name)
    phantom = get_phantom(phantom_name)
    run = scripted_runs.get(name, phantom_name)
    result, finite = run.result, run.finite
    tip_vessel = which_vessel(phantom, run.tip_xy_mm)
    assert result.reached, result.message
    assert tip_vessel == result.tip_vessel == scenario.target_vessel
    ostium = phantom.vessel(scenario.target_vessel).centerline_mm[0]
    assert np.hypot(*(run.tip_xy_mm - ostium)) >= scenario.route[-1].depth_mm
    assert finite and all(finite)
    assert len(finite) == len(result.waypoints)
    assert result.waypoints[-1] == run.final
    steps = np.diff(np.array([(0.0, 0.0), *result.waypoints]), axis=0)
    assert np.abs(steps[:, 0]).max() <= 2.0 + 1e-9 and np.abs(steps[:, 1]).max() <= 10.0 + 1e-9


def test_a_script_that_misses_says_so():
    # only the straight-ahead orientation and a short insertion budget: the tip stays in the arch
    scenario = Scenario("short", "lsa", "too short", (Leg("lsa", (0.0,)),), approach_mm=20.0)
    result = run_scenario(scenario, max_insertion_mm=40.0)
    assert not result.reached and result.tip_vessel == "descending-aorta"
    assert "not reached" in result.message


def test_a_route_must_end_in_the_target():
    with pytest.raises(ValueError, match="must end in 'lsa'"):
        Scenario("bad", "lsa", "ends elsewhere", (Leg("lcca", (0.0,)),))


def test_unknown_scenario_names_the_available_ones():
    with pytest.raises(UnknownScenarioError, match="lsa") as info:
        get_scenario("aortic-valve")
    assert isinstance(info.value, KeyError)


class PathSimulator:
    """A stand-in for the physics with known outcomes: the tip runs along the vessel
    centerlines from the access point (descending aorta, arch), and at the arch it drops
    into the branch that `branch_for(rotation_deg, visit)` names for the rotation in force
    when the tip passes that branch's ostium (visit: how often the tip has come there)."""

    def __init__(self, phantom, branch_for) -> None:
        self.phantom, self.branch_for = phantom, branch_for
        self.state = WireState(0.0, 0.0, np.zeros(1), np.zeros((1, 2)), np.zeros(1))
        descending = phantom.vessel("descending-aorta").centerline_mm
        arch = phantom.vessel("arch").centerline_mm  # it overlaps the descending aorta's end
        after = np.argmin(np.hypot(*(arch - descending[-1]).T)) + 1
        aorta = np.vstack([descending, arch[after:]])
        self.aorta = aorta
        self.visits = 0
        self.path: np.ndarray | None = None  # the path the tip follows past the branch point
        self.split_mm = 60.0  # the tip decides its branch when it passes here

    def _route(self, rotation_deg: float) -> np.ndarray:
        branch = self.branch_for(rotation_deg, self.visits)
        self.visits += 1
        if branch is None:  # on along the arch
            return self.aorta
        ostium = self.phantom.vessel(branch).centerline_mm
        last = np.argmin(np.hypot(*(self.aorta - ostium[0]).T))  # the arch beside the ostium
        return np.vstack([self.aorta[:last + 1], ostium])

    def step(self, insertion_mm: float, rotation_deg: float) -> WireState:
        if insertion_mm <= self.split_mm:
            self.path = None
        elif self.path is None:
            self.path = self._route(rotation_deg)
        path = self.aorta if self.path is None else self.path
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        tip = np.array([np.interp(insertion_mm, s, path[:, 0]),
                        np.interp(insertion_mm, s, path[:, 1])])
        self.state = WireState(insertion_mm, rotation_deg, np.array([0.0, insertion_mm]),
                               np.vstack([path[0], tip]), np.zeros(2))
        return self.state

    def shape_world(self, state=None):
        st = state or self.state
        return np.column_stack([st.s_mm, st.xy, st.psi])


def _lsa_scenario(rotations):
    return Scenario("lsa", "lsa", "test", (Leg("lsa", rotations, 20.0),), approach_mm=40.0)


def test_the_closed_loop_retries_other_orientations_until_the_target():
    phantom = get_phantom("aortic-arch")
    # only the 150-degree tip (a fan orientation, not one of the leg's own) enters the LSA
    sim = PathSimulator(phantom, lambda rotation, visit: "lsa" if rotation == 150.0 else "lcca")
    result = run_scenario(_lsa_scenario((120.0, 90.0)), sim)
    assert result.reached and result.tip_vessel == "lsa", result.message
    assert "lsa at 120 deg: wrong:lcca" in result.message
    assert "lsa at 90 deg: wrong:lcca" in result.message
    assert "lsa at 150 deg, 20 mm further back: reached" in result.message
    tried = [a.rotation_deg for a in leg_attempts(Leg("lsa", (120.0, 90.0), 20.0), True)]
    assert tried.index(150.0) > 1  # it was found by the search, not given


def test_a_path_that_changes_from_try_to_try_is_still_followed():
    phantom = get_phantom("aortic-arch")
    # the same orientation fails twice, then works: another friction history, another path
    sim = PathSimulator(phantom, lambda rotation, visit: "lsa" if visit >= 2 else "lcca")
    result = run_scenario(_lsa_scenario((120.0,)), sim)
    assert result.reached, result.message
    assert result.message.count("wrong:lcca") == 2


def test_the_search_is_bounded_and_says_what_it_tried():
    phantom = get_phantom("aortic-arch")
    sim = PathSimulator(phantom, lambda rotation, visit: "lcca")
    result = run_scenario(_lsa_scenario((120.0, 90.0)), sim, max_attempts=5)
    assert not result.reached
    assert result.message.startswith("lsa not reached after 5 tries: ")
    assert result.message.count("wrong:lcca") == 5
    exhausted = run_scenario(_lsa_scenario((120.0,)), PathSimulator(
        phantom, lambda rotation, visit: "lcca"))
    assert not exhausted.reached
    assert exhausted.message.count(";") + 1 == len(leg_attempts(Leg("lsa", (120.0,)), True))
    with pytest.raises(ValueError, match="max_attempts"):
        run_scenario(_lsa_scenario((120.0,)), sim, max_attempts=0)


def test_an_intermediate_leg_is_redone_when_the_next_one_cannot_be_done_from_it():
    phantom = get_phantom("aortic-arch")
    scenario = Scenario("two", "lsa", "test", (Leg("arch", (180.0,), 10.0),
                                               Leg("lsa", (120.0,), 20.0)), approach_mm=40.0)
    # the LSA leg's own retries never pull the tip back past the branch point: only a redone
    # arch leg gives the tip another path
    sim = PathSimulator(phantom, lambda rotation, visit: "lsa" if visit >= 1 else "lcca")
    result = run_scenario(scenario, sim)
    assert result.reached, result.message
    lsa_tries = len(leg_attempts(scenario.route[1], True))
    assert result.message.count("; lsa at") == lsa_tries + 1  # all of them, then the redo's
    assert result.message.count("; arch at") == 2  # the first leg was done twice


def test_orientations_are_distinct_tips():
    attempts = leg_attempts(Leg("x", (180.0, 170.0), 5.0), last=False)
    tips = [round(np.cos(np.radians(a.rotation_deg)), 3) for a in attempts if a.back_mm]
    assert len(set(tips)) == len(tips)  # 190 would be 170 again: never tried twice
    assert all(0.0 <= a.rotation_deg <= 180.0 for a in attempts)
    assert {a.depth_mm for a in attempts} == {5.0, 8.0, 3.0}
    assert {a.depth_mm for a in leg_attempts(Leg("x", (0.0,), 15.0), last=True)} == {15.0}

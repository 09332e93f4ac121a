"""Scripted cannulations: every script reaches its target branch in every phantom with finite
shapes and small increments; a script that cannot says so."""

import numpy as np
import pytest

from lumenforce.core.profiles import get_profile
from lumenforce.sim.navigation import GuidewireSimulator, NavigationSettings
from lumenforce.sim.phantom import which_vessel
from lumenforce.sim.phantom_library import PHANTOMS, get_phantom
from lumenforce.sim.scenarios import (
    SCENARIOS,
    Leg,
    Scenario,
    UnknownScenarioError,
    get_scenario,
    run_scenario,
)


@pytest.mark.parametrize("phantom_name", sorted(PHANTOMS))
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_each_script_reaches_its_target_in_each_phantom(name, phantom_name):
    scenario = get_scenario(name)
    sim = GuidewireSimulator(get_phantom(phantom_name), get_profile("stiff-035").case_fields(),
                             NavigationSettings(mu=0.05))
    finite: list[bool] = []
    result = run_scenario(scenario, sim,
                          on_step=lambda s: finite.append(bool(np.isfinite(
                              sim.shape_world(s)).all())))
    tip_vessel = which_vessel(sim.phantom, sim.shape_world()[-1, 1:3])
    assert result.reached, result.message
    assert tip_vessel == result.tip_vessel == scenario.target_vessel
    ostium = sim.phantom.vessel(scenario.target_vessel).centerline_mm[0]
    assert np.hypot(*(sim.shape_world()[-1, 1:3] - ostium)) >= scenario.route[-1].depth_mm
    assert finite and all(finite)
    assert len(finite) == len(result.waypoints)
    assert result.waypoints[-1] == (sim.state.insertion_mm, sim.state.rotation_deg)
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

"""Navigation physics: the wire stays in the lumen, is in equilibrium, and enters branches."""

import math

import numpy as np
import pytest

from lumenforce.core.fem.element import element_state
from lumenforce.core.profiles import get_profile
from lumenforce.sim.navigation import GuidewireSimulator, NavigationSettings, SimulationError
from lumenforce.sim.phantom import signed_distance, which_vessel
from lumenforce.sim.phantom_library import get_phantom

PHANTOM = get_phantom("aortic-arch")
WIRE = get_profile("stiff-035").case_fields()


@pytest.fixture(scope="module")
def pushed():
    """The wire pushed 200 mm up the descending aorta, over the arch (mu = 0.05)."""
    sim = GuidewireSimulator(PHANTOM, WIRE, NavigationSettings(mu=0.05))
    states = [sim.step(float(length), 0.0).s_mm.copy() for length in range(10, 201, 10)]
    return sim, states


def test_the_wire_never_penetrates_the_wall(pushed):
    sim, _ = pushed
    shape = sim.shape_world()
    fine = np.linspace(0, shape[-1, 0], 2000)
    points = np.column_stack([np.interp(fine, shape[:, 0], shape[:, 1]),
                              np.interp(fine, shape[:, 0], shape[:, 2])])
    sd, _ = signed_distance(PHANTOM, points)
    assert (sd + sim.radius_mm).max() < 0.1  # surface at most 0.1 mm into the wall


def test_the_wire_is_in_equilibrium_with_the_wall_forces(pushed):
    sim, _ = pushed
    state = sim.state
    model = sim._model(state.insertion_mm, state.rotation_deg)
    el = element_state(model, state.xy, state.psi)
    # the clamp's reaction (the first element's internal force on the base node) balances the
    # wall forces on the wire: their sum is zero
    clamp = el.force[0, :2]
    wall_total = state.point_force_N.sum(axis=0)
    assert np.abs(wall_total).max() > 1e-3
    assert np.allclose(clamp + wall_total, 0.0, atol=1e-5 * np.abs(wall_total).max())


def test_past_a_limit_point_the_wire_snaps_to_a_true_equilibrium(monkeypatch):
    # pushed with the tip to the image right, the wire buckles at the top of the descending
    # aorta: Newton alone finds no nearby equilibrium, the proximal walk does
    sim = GuidewireSimulator(PHANTOM, WIRE, NavigationSettings(mu=0.0))
    walks = []
    relax = sim._relax
    monkeypatch.setattr(sim, "_relax", lambda *a: walks.append(1) or relax(*a))
    for length in range(60, 101, 2):
        sim.step(float(length), 0.0)
    assert walks
    state = sim.state
    el = element_state(sim._model(state.insertion_mm, 0.0), state.xy, state.psi)
    wall_total = state.point_force_N.sum(axis=0)
    assert np.abs(wall_total).max() > 1e-3
    assert np.allclose(el.force[0, :2] + wall_total, 0.0, atol=1e-5)  # the solver tolerance


def test_the_wire_reaches_the_arch_and_pushes_on_the_phantom(pushed):
    sim, _ = pushed
    tip = sim.shape_world()[-1, 1:3]
    assert which_vessel(PHANTOM, tip) in {"arch", "lsa", "lcca", "bct", "ascending-aorta"}
    fx, fy, _ = sim.resultant_on_phantom()
    assert math.hypot(fx, fy) > 1e-4  # the wire leans on the walls


def test_rotation_turns_the_angled_tip_to_the_other_side():
    sim = GuidewireSimulator(PHANTOM, WIRE, NavigationSettings(mu=0.0))
    sim.step(30.0, 0.0)
    left = sim.state.psi[-1] - sim.state.psi[-8]
    sim.step(30.0, 180.0)
    right = sim.state.psi[-1] - sim.state.psi[-8]
    assert left * right < 0 and abs(abs(left) - abs(right)) < 0.2 * abs(left)


def test_bad_commands_and_dead_ends_give_clear_errors():
    sim = GuidewireSimulator(PHANTOM, WIRE)
    with pytest.raises(SimulationError, match="not finite"):
        sim.step(float("nan"), 0.0)
    with pytest.raises(SimulationError, match=">= 0"):
        sim.step(-1.0, 0.0)
    dead_end = GuidewireSimulator(PHANTOM, WIRE, NavigationSettings(mu=0.0))
    with pytest.raises(SimulationError, match="dead end"):
        dead_end.step(400.0, 0.0)  # the straight push ends in the left subclavian's tip
    assert np.all(np.isfinite(dead_end.state.xy))  # the last good state is kept
    tip = dead_end.shape_world()[-1, 1:3]
    assert which_vessel(PHANTOM, tip) == "lsa"
    assert 200.0 < dead_end.state.insertion_mm < 400.0
    dead_end.step(dead_end.state.insertion_mm - 10.0, 0.0)  # retracting is allowed


def _total_potential(sim, model, xy, psi):
    """Strain energy plus the wall penalty's potential (its force integrated over the depth,
    numerically): what a frictionless quasi-static equilibrium must minimise."""
    from lumenforce.sim.navigation import _contact_points

    cfg = sim.settings
    strain = element_state(model, xy, psi).energy_Nmm.sum()
    depth, _, _ = sim._wall(_contact_points(xy))
    z = np.linspace(-12.0, max(12.0, depth.max() / cfg.onset_mm), 200001)
    softplus = np.logaddexp(0.0, z)
    table = np.concatenate([[0.0], np.cumsum(0.5 * (softplus[1:] + softplus[:-1]) * np.diff(z))])
    penalty = cfg.penalty_n_mm * cfg.onset_mm**2 * np.interp(depth / cfg.onset_mm, z, table)
    return strain + penalty[depth / cfg.onset_mm > -12.0].sum()


def test_a_frictionless_equilibrium_is_a_minimum_of_the_total_potential():
    sim = GuidewireSimulator(PHANTOM, WIRE, NavigationSettings(mu=0.0))
    for length in range(10, 141, 10):
        sim.step(float(length), 0.0)
    state = sim.state
    assert len(state.point_force_N)  # the wire leans on the wall
    model = sim._model(state.insertion_mm, 0.0)
    base = _total_potential(sim, model, state.xy, state.psi)
    rng = np.random.default_rng(3)
    for _ in range(5):
        v = rng.normal(size=(len(state.psi), 3))
        v[0] = 0.0  # the clamp
        eps = 1e-3
        up = _total_potential(sim, model, state.xy + eps * v[:, :2], state.psi + eps * v[:, 2])
        down = _total_potential(sim, model, state.xy - eps * v[:, :2], state.psi - eps * v[:, 2])
        # stationary (no first-order change) and stable (the second-order change is positive)
        assert up - base > 0 and down - base > 0
        assert abs(up - down) < 0.05 * (up + down - 2 * base)

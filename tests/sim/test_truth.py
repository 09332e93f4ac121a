"""Truth contacts: the simulator's point forces grouped into camera-like contacts."""

import math

import numpy as np

from lumenforce.core.profiles import get_profile
from lumenforce.sim.navigation import GuidewireSimulator, NavigationSettings, WireState
from lumenforce.sim.phantom_library import get_phantom
from lumenforce.sim.truth import truth_contacts

SIM = GuidewireSimulator(get_phantom("aortic-arch"), get_profile("stiff-035").case_fields(),
                         NavigationSettings(mu=0.0))


def _state(points_s, forces, normals):
    n = len(points_s)
    xy = np.column_stack([np.asarray(points_s, float), np.zeros(n)])
    return WireState(100.0, 0.0, np.zeros(1), np.zeros((1, 2)), np.zeros(1),
                     np.asarray(points_s, float), xy, np.asarray(forces, float),
                     np.asarray(normals, float))


def test_a_stretch_against_one_wall_is_one_contact_with_the_total_force():
    state = _state([10.0, 10.6, 11.2, 40.0], [[0, -0.01], [0, -0.03], [0, -0.01], [0, 0.02]],
                   [[0, 1], [0, 1], [0, 1], [0, -1]])
    rows = truth_contacts(SIM, state)
    assert len(rows) == 2
    first = rows[0]
    assert math.isclose(first["f_N"], 0.05) and math.isclose(first["s_mm"], 10.6)
    # the wall pushes into the lumen: fn positive, no tangential part for a normal force
    assert math.isclose(first["fn_N"], 0.05, rel_tol=1e-9) and abs(first["ft_N"]) < 1e-12
    fx, fy = SIM.frame.vector_to_world(0.0, -0.05)
    assert math.isclose(first["fx_N"], fx, abs_tol=1e-12)
    assert math.isclose(first["fy_N"], fy, abs_tol=1e-12)


def test_tiny_near_contact_forces_are_not_contacts_and_offsets_apply():
    state = _state([10.0, 50.0], [[0, -1e-4], [0, -0.02]], [[0, 1], [0, 1]])
    rows = truth_contacts(SIM, state, s_offset_mm=5.0)
    assert len(rows) == 1 and math.isclose(rows[0]["s_mm"], 45.0)


def test_the_simulated_wire_in_the_arch_has_contacts_that_balance_the_clamp():
    sim = GuidewireSimulator(get_phantom("aortic-arch"), get_profile("stiff-035").case_fields(),
                             NavigationSettings(mu=0.0))
    state = sim.step(150.0, 0.0)
    rows = truth_contacts(sim, state)
    assert rows
    total = np.sum([[r["fx_N"], r["fy_N"]] for r in rows], axis=0)
    all_points = np.array([sim.frame.vector_to_world(*f) for f in state.point_force_N]).sum(0)
    assert np.allclose(total, all_points, atol=len(state.point_force_N) * 1e-3)

"""The solve_case contract: result layout, equilibrium, warm starts, and clear errors."""

import copy
import math

import numpy as np
import pytest

from lumenforce.core.fem import solve_case
from lumenforce.errors import CaseError, ConvergenceError
from tests.core.fem.cases import MATERIAL, guidewire_contact_case

LOADS = [{"s_mm": 120.0, "fx_N": 0.01, "fy_N": -0.06}, {"s_mm": 230.0, "fx_N": 0.0, "fy_N": 0.03}]


def test_result_has_the_contract_keys_and_finite_values():
    result = solve_case({**MATERIAL, "loads": LOADS, "prescribed": [
        {"s_mm": 60.0, "x_mm": 59.9, "y_mm": 1.5}]})
    assert set(result) >= {"reactions", "contact_forces", "base_reaction", "shape", "internal",
                           "max_stress_MPa", "max_stress_s_mm", "strain_energy_Nmm",
                           "iterations", "converged", "seconds"}
    assert result["converged"] is True
    assert set(result["reactions"][0]) == {"s_mm", "fx_N", "fy_N", "f_N"}
    assert set(result["base_reaction"]) == {"fx_N", "fy_N", "m_Nmm"}
    shape = np.array(result["shape"])
    assert shape.shape[1] == 4 and shape[0].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert shape[-1, 0] == pytest.approx(250.0)
    assert np.all(np.isfinite(np.array(result["internal"])))
    assert result["max_stress_s_mm"] is not None and result["max_stress_MPa"] > 0


def _total_force_and_moment(result, loads):
    items = [(ld["s_mm"], ld["fx_N"], ld["fy_N"]) for ld in loads]
    items += [(r["s_mm"], r["fx_N"], r["fy_N"]) for r in result["reactions"]]
    shape = np.array(result["shape"])
    force = np.array([result["base_reaction"]["fx_N"], result["base_reaction"]["fy_N"]])
    moment = result["base_reaction"]["m_Nmm"]
    for s, fx, fy in items:
        x, y = np.interp(s, shape[:, 0], shape[:, 1]), np.interp(s, shape[:, 0], shape[:, 2])
        force += (fx, fy)
        moment += x * fy - y * fx
    for c in result["contact_forces"]:
        force += (c["fx_N"], c["fy_N"])
        moment += c["x_mm"] * c["fy_N"] - c["y_mm"] * c["fx_N"]
    return force, moment


def test_global_equilibrium_of_loads_reactions_contacts_and_base():
    case = guidewire_contact_case()
    case["loads"] = LOADS
    case["prescribed"] = [{"s_mm": 45.0, "x_mm": 44.9, "y_mm": 0.8}]
    result = solve_case(case)
    force, moment = _total_force_and_moment(result, LOADS)
    assert np.abs(force).max() < 1e-8
    assert abs(moment) < 1e-6


def test_max_stress_is_the_largest_bending_moment_over_the_section_modulus():
    result = solve_case({**MATERIAL, "loads": LOADS})
    moments = np.abs(np.array(result["internal"])[:, 3])
    d = MATERIAL["diameter_mm"]
    section_modulus = math.pi * d**3 / 32
    assert result["max_stress_MPa"] >= moments.max() / section_modulus * (1 - 1e-9)
    # the bending moment at the base is the base reaction moment
    base_moment = abs(result["base_reaction"]["m_Nmm"])
    assert result["max_stress_MPa"] * section_modulus >= base_moment - 1e-9


def test_strain_energy_equals_the_work_of_a_small_load():
    """Linear regime: U = 1/2 F.u for a load applied from zero."""
    load = [{"s_mm": 250.0, "fx_N": 0.0, "fy_N": 1e-4}]
    result = solve_case({**MATERIAL, "loads": load})
    tip_y = result["shape"][-1][2] - solve_case(MATERIAL)["shape"][-1][2]
    assert result["strain_energy_Nmm"] == pytest.approx(0.5 * 1e-4 * tip_y, rel=1e-3)


def test_warm_start_from_another_length_and_mesh_gives_the_cold_answer_cheaper():
    case = guidewire_contact_case()
    cold = solve_case(case)
    earlier = solve_case({**case, "length_mm": 246.0, "elements": 60})
    warm = solve_case({**case, "initial": earlier})
    for a, b in zip(warm["contact_forces"], cold["contact_forces"], strict=True):
        assert a["f_N"] == pytest.approx(b["f_N"], rel=1e-6)
    nearby = copy.deepcopy(case)
    for c in nearby["contacts"]:
        c["x_mm"] += 0.01
    again = solve_case({**nearby, "initial": cold})
    assert again["iterations"] < solve_case(nearby)["iterations"]


def test_contact_found_where_the_wire_passes_the_wall_point_from_a_poor_guess():
    exact = solve_case(guidewire_contact_case())
    guessed = solve_case(guidewire_contact_case(offset_mm=4.0))
    for a, b in zip(guessed["contact_forces"], exact["contact_forces"], strict=True):
        assert a["s_mm"] == pytest.approx(b["s_mm"], abs=1e-6)
        assert a["fx_N"] == pytest.approx(b["fx_N"], abs=1e-9)


@pytest.mark.parametrize(("change", "field"), [
    ({"length_mm": -5.0}, "length_mm"),
    ({"length_mm": "long"}, "length_mm"),
    ({"ei_profile": [[0, 8.0], [50, 0.0]]}, "ei_profile[1][1]"),
    ({"ei_profile": [[0, 8.0], [0, 9.0]]}, "ei_profile[1][0]"),  # a step at the tip
    ({"ei_profile": [[0, 8.0], [50, 9.0], [50, 30.0], [50, 40.0]]}, "ei_profile[3][0]"),
    ({"ei_profile": []}, "ei_profile"),
    ({"ei_profile": [[0, float("nan")]]}, "ei_profile[0][1]"),
    ({"elements": 0}, "elements"),
    ({"kga_N": -1.0}, "kga_N"),
    ({"loads": [{"s_mm": 0.0, "fx_N": 0.0, "fy_N": 1.0}]}, "loads[0].s_mm"),
    ({"loads": [{"s_mm": 251.0, "fx_N": 0.0, "fy_N": 1.0}]}, "loads[0].s_mm"),
    ({"loads": [{"s_mm": 20.0, "fy_N": 1.0}]}, "loads[0]"),
    ({"prescribed": [{"s_mm": 20.0, "x_mm": 20.0, "y_mm": 0.0},
                     {"s_mm": 20.0, "x_mm": 20.0, "y_mm": 0.1}]}, "prescribed"),
    ({"contacts": [{"s_mm": 20.0, "x_mm": 20.0, "y_mm": 0.0, "nx": 0.0, "ny": 0.0}]},
     "contacts[0]"),
    ({"contacts": [{"s_mm": 20.0, "x_mm": 20.0, "y_mm": 0.0, "nx": 0.0, "ny": 1.0,
                    "mu": 0.1}]}, "contacts[0].mu"),
    ({"lenght_mm": 250.0}, "lenght_mm"),
    ({"initial": {"shape": [[0, 0, 0]]}}, "initial.shape"),
])
def test_bad_input_names_the_field(change, field):
    with pytest.raises(CaseError) as info:
        solve_case({**MATERIAL, "loads": LOADS, **change})
    assert info.value.field == field
    assert field in str(info.value)


def test_an_integral_float_element_count_is_an_element_count():
    a = solve_case({**MATERIAL, "loads": LOADS, "elements": 60.0})
    b = solve_case({**MATERIAL, "loads": LOADS, "elements": 60})
    assert a["shape"] == b["shape"]
    with pytest.raises(CaseError, match="elements"):
        solve_case({**MATERIAL, "loads": LOADS, "elements": 60.5})


def test_missing_required_keys():
    with pytest.raises(CaseError, match="length_mm"):
        solve_case({"ei_profile": [[0, 1.0]]})
    with pytest.raises(CaseError, match="ei_profile"):
        solve_case({"length_mm": 10.0})


def test_unreachable_points_raise_convergence_error_not_garbage():
    """A point farther from the base than the wire is long cannot be reached."""
    with pytest.raises(ConvergenceError) as info:
        solve_case({**MATERIAL, "prescribed": [{"s_mm": 100.0, "x_mm": 180.0, "y_mm": 0.0}]})
    assert info.value.residual_history

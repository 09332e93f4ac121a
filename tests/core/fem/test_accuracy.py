"""Accuracy against truths the FEM did not produce: the exact elastica, linear Timoshenko
theory, and the independent continuum solution of realistic inverse problems."""

import numpy as np
import pytest

from lumenforce.bench.convergence import (
    contact_references,
    convergence_table,
    observed_order,
    pinned_references,
    relative_errors,
)
from lumenforce.core.fem import solve_case
from tests.support.elastica_exact import cantilever_tip_load


@pytest.mark.parametrize("alpha", [1.0, 2.0, 3.0, 5.0, 7.5, 10.0])
def test_cantilever_tip_load_matches_the_exact_elastica(alpha):
    length, ei = 100.0, 50.0
    load = alpha * ei / length**2
    result = solve_case({"length_mm": length, "ei_profile": [[0.0, ei]], "ea_N": 1e7,
                         "loads": [{"s_mm": length, "fx_N": 0.0, "fy_N": load}]})
    x_exact, y_exact, angle_exact = cantilever_tip_load(alpha)
    _, x, y, angle = result["shape"][-1]
    assert x / length == pytest.approx(x_exact, rel=5e-3)
    assert y / length == pytest.approx(y_exact, rel=5e-3)
    # the displacement itself, not only the position, within 0.5 %
    assert (length - x) / length == pytest.approx(1 - x_exact, rel=5e-3)
    assert angle == pytest.approx(angle_exact, rel=5e-3)


def test_linear_timoshenko_cantilever():
    length, ei, kga, load = 60.0, 20.0, 400.0, 1e-6
    result = solve_case({"length_mm": length, "ei_profile": [[0.0, ei]], "ea_N": 1e6,
                         "kga_N": kga, "loads": [{"s_mm": length, "fx_N": 0.0, "fy_N": load}]})
    exact = load * length**3 / (3 * ei) + load * length / kga
    assert result["shape"][-1][2] == pytest.approx(exact, rel=1e-3)
    euler = solve_case({"length_mm": length, "ei_profile": [[0.0, ei]], "ea_N": 1e6,
                        "loads": [{"s_mm": length, "fx_N": 0.0, "fy_N": load}]})
    assert euler["shape"][-1][2] == pytest.approx(load * length**3 / (3 * ei), rel=1e-3)


CONTACTS = contact_references()
PINNED = pinned_references()


@pytest.mark.parametrize("reference", CONTACTS + PINNED,
                         ids=lambda r: f"{r.kind}-{len(r.forces_N)}")
def test_default_mesh_is_within_half_a_percent_of_the_continuum(reference):
    assert relative_errors(reference, None).max() < 5e-3


def test_contacts_with_a_wrong_arc_length_guess_still_match_the_continuum():
    for reference in CONTACTS:
        case = {**reference.case, "contacts": [
            {**c, "s_mm": c["s_mm"] + 1.5} for c in reference.case["contacts"]]}
        got = np.array([[f["fx_N"], f["fy_N"]] for f in solve_case(case)["contact_forces"]])
        err = np.hypot(*(got - reference.forces_N).T) / np.hypot(*reference.forces_N.T)
        assert err.max() < 5e-3


def test_pinned_inverse_converges_at_least_quadratically():
    rows = convergence_table(PINNED, (25, 50, 100, 200))
    assert observed_order(rows) > 2.0
    assert rows[-1][1] < rows[0][1] / 100


def test_contact_inverse_converges_to_the_continuum():
    rows = convergence_table(CONTACTS, (25, 50, 100))
    assert rows[-1][1] < 1e-4
    assert rows[-1][1] < rows[0][1]

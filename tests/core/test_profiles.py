"""Built-in guidewire profiles: physical plausibility and case-dict contract."""

import math

import numpy as np
import pytest

from lumenforce.core.profiles import (
    PROFILES,
    GuidewireProfile,
    UnknownProfileError,
    get_profile,
    rod_ea_N,
    rod_ei_Nmm2,
    rod_kga_N,
)
from lumenforce.errors import LumenForceError

NAMES = sorted(PROFILES)
ANGLED = ["zipwire-stiff-035", "glide-standard-035"]


def _ei_at(p: GuidewireProfile, d_mm):
    d, ei = np.array(p.ei_profile).T
    return np.interp(d_mm, d, ei)  # piecewise linear, constant beyond ends (solver contract)


def test_required_profiles_present():
    assert "zipwire-stiff-035" in PROFILES
    assert len(PROFILES) >= 3
    for name, p in PROFILES.items():
        assert p.name == name


@pytest.mark.parametrize("name", NAMES)
def test_ei_positive_monotone_and_plateau(name):
    p = get_profile(name)
    d, ei = np.array(p.ei_profile).T
    assert np.all(ei > 0)
    assert d[0] == 0.0 and np.all(np.diff(d) > 0)
    assert np.all(np.diff(ei) >= 0)  # non-decreasing from the tip
    assert ei[-1] > 10 * ei[0]       # soft tip, much stiffer body
    # plateau: the last two table points share the body value and d >= 500 mm is covered
    assert ei[-1] == ei[-2] and d[-1] >= 500.0


@pytest.mark.parametrize("name", NAMES)
def test_documented_as_approximate(name):
    p = get_profile(name)
    assert "APPROXIMATE" in p.source and "APPROXIMATE" in p.description


def test_zipwire_numbers_match_paper_shape_and_estimates():
    p = get_profile("zipwire-stiff-035")
    assert p.diameter_mm == pytest.approx(0.889, abs=1e-3)
    assert 5.0 <= _ei_at(p, 0.0) <= 10.0
    assert 20.0 <= _ei_at(p, 50.0) <= 80.0
    assert 100.0 <= _ei_at(p, 100.0) <= 200.0
    plateau = _ei_at(p, 500.0)
    assert 300.0 <= plateau <= 400.0
    # rigidity changes within 150 mm of the tip and is constant beyond (paper)
    assert _ei_at(p, 140.0) < plateau
    assert np.allclose(_ei_at(p, np.linspace(150.0, 600.0, 50)), plateau)
    # below the solid 0.89 mm nitinol rod: 40e3 * pi * 0.889^4 / 64 ~ 1.23e3 N mm^2
    assert plateau < 40e3 * math.pi * 0.889**4 / 64


def test_zipwire_stiffer_than_standard_everywhere():
    d = np.linspace(0, 500, 101)
    stiff, std = get_profile("zipwire-stiff-035"), get_profile("glide-standard-035")
    assert np.all(_ei_at(stiff, d) > _ei_at(std, d))


@pytest.mark.parametrize("name", ANGLED)
def test_angled_tip_total_bend_is_45_degrees(name):
    p = get_profile(name)
    d, k = np.array(p.rest_curvature).T
    assert np.all(k >= 0) and k[-1] == 0.0 and d[-1] <= 20.0
    grid = np.linspace(0.0, 100.0, 200001)  # beyond the table end kappa0 stays 0
    kappa = np.interp(grid, d, k)
    bend = np.sum(0.5 * (kappa[1:] + kappa[:-1]) * np.diff(grid))
    assert math.degrees(bend) == pytest.approx(45.0, abs=0.05)
    assert k[0] == pytest.approx((math.pi / 4) / 15.0, rel=1e-12)


def test_straight_wire_has_no_rest_curvature_key():
    p = get_profile("coronary-straight-014")
    assert p.rest_curvature == ()
    assert "rest_curvature" not in p.case_fields()
    assert p.diameter_mm == pytest.approx(0.356, abs=1e-3)


@pytest.mark.parametrize("name", NAMES)
def test_case_fields(name):
    p = get_profile(name)
    f = p.case_fields()
    expected = {"ei_profile", "ea_N", "kga_N", "diameter_mm"}
    if p.rest_curvature:
        expected.add("rest_curvature")
    assert set(f) == expected
    assert f["ei_profile"] == [list(r) for r in p.ei_profile]
    assert all(isinstance(v, float) for row in f["ei_profile"] for v in row)
    assert f["ea_N"] == p.ea_N and f["kga_N"] == p.kga_N and f["diameter_mm"] == p.diameter_mm
    # kGA / EA = 0.9 / (2 * 1.33) for a solid circle
    assert f["kga_N"] / f["ea_N"] == pytest.approx(0.9 / 2.66, rel=1e-4)


def test_zipwire_axial_and_shear_stiffness_of_body_core():
    p = get_profile("zipwire-stiff-035")
    area = math.pi * 0.65**2 / 4  # 0.3318 mm^2 body core
    assert p.ea_N == pytest.approx(40e3 * area, rel=1e-4)                  # ~1.327e4 N
    assert p.kga_N == pytest.approx(0.9 * 40e3 / 2.66 * area, rel=1e-4)    # ~4.49e3 N


def test_rod_formulas_against_hand_values():
    # d = 1 mm, E = 64e3 / pi -> EI = 1000 exactly; EA = 16e3; kGA = 0.9 * 16e3 / 2.66
    e = 64e3 / math.pi
    assert rod_ei_Nmm2(e, 1.0) == pytest.approx(1000.0)
    assert rod_ea_N(e, 1.0) == pytest.approx(16e3)
    assert rod_kga_N(e, 1.0) == pytest.approx(0.9 * 16e3 / 2.66)


def test_unknown_profile_error_lists_names():
    with pytest.raises(UnknownProfileError) as info:
        get_profile("no-such-wire")
    assert isinstance(info.value, KeyError)
    assert isinstance(info.value, LumenForceError)
    msg = str(info.value)
    assert "no-such-wire" in msg
    for name in PROFILES:
        assert name in msg


def test_profile_is_frozen():
    p = get_profile("zipwire-stiff-035")
    with pytest.raises(AttributeError):
        p.ea_N = 1.0  # type: ignore[misc]


def test_rotation_turns_the_tip_curvature_out_of_the_plane():
    from lumenforce.core.profiles import rotated_material

    material = get_profile("stiff-035").case_fields()
    table = np.array(material["rest_curvature"])
    for rotation, factor in ((0.0, 1.0), (180.0, -1.0), (90.0, 0.0), (60.0, 0.5)):
        turned = np.array(rotated_material(material, rotation)["rest_curvature"])
        assert np.allclose(turned[:, 0], table[:, 0])
        assert np.allclose(turned[:, 1], factor * table[:, 1], atol=1e-12)
    straight = get_profile("coronary-straight-014").case_fields()
    assert rotated_material(straight, 90.0) is straight


HARRISON_GPA = {"amplatz-035": 9.5, "amplatz-stiff-035": 17.0, "extra-stiff-035": 29.2,
                "super-stiff-035": 60.3, "ultra-stiff-035": 65.4, "backup-meier-035": 139.6,
                "lunderquist-extra-stiff-035": 158.4}


@pytest.mark.parametrize("name", sorted(HARRISON_GPA))
def test_the_stiff_wires_shafts_are_harrisons_moduli(name):
    p = get_profile(name)
    # E * I of the nominal 0.035 in section: I = pi * 0.889^4 / 64 = 0.030658 mm^4
    shaft = HARRISON_GPA[name] * 1e3 * 0.0306581
    assert _ei_at(p, 80.0) == pytest.approx(shaft, rel=1e-4)
    assert np.allclose(_ei_at(p, np.linspace(80.0, 600.0, 27)), _ei_at(p, 80.0))
    assert _ei_at(p, 0.0) < 0.05 * shaft  # a soft tip: assumed, and said so
    assert p.measured_from_tip_mm == 80.0 and "assumed" in p.provenance
    assert "Harrison" in p.source and "J Endovasc Ther 2011;18:797" in p.source
    assert "MEASURED" in p.description and "not measured" in p.description
    assert p.diameter_mm == pytest.approx(0.889)


def test_the_stiff_wires_rank_by_their_moduli_and_estimates_say_nothing_is_measured():
    ranked = sorted(HARRISON_GPA, key=HARRISON_GPA.get)
    shafts = [_ei_at(get_profile(n), 300.0) for n in ranked]
    assert np.all(np.diff(shafts) > 0)
    assert shafts[0] == pytest.approx(291.2, abs=0.2) and shafts[-1] == pytest.approx(4856, abs=2)
    assert get_profile("zipwire-stiff-035").measured_from_tip_mm is None
    assert "nothing measured" in get_profile("zipwire-stiff-035").provenance

"""OpenSees pinned reference against linear beam theory and the elliptic-integral elastica."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq
from scipy.special import ellipe, ellipeinc, ellipk, ellipkinc

from lumenforce.bench import opensees_ref as ref

try:  # importorskip only catches ImportError; a broken wheel raises RuntimeError inside
    ref.load_opensees()
except ImportError:
    pytest.skip("openseespy not available", allow_module_level=True)

L, EI = 100.0, 100.0


def _linear_pin(s_pin, ei_of_s, delta, kga=None):
    """Linear cantilever theory for a transverse force F at s_pin with deflection delta there.

    Returns (F, x_pin): F = delta / flexibility, x_pin = s_pin - 0.5*int w'^2 (the second-order
    foreshortening of an inextensible centreline, so the pin induces no spurious tension).
    """
    shear = 0.0 if kga is None else 1.0 / kga
    flex = quad(lambda s: (s_pin - s) ** 2 / ei_of_s(s), 0, s_pin, points=[50.0])[0]
    force = delta / (flex + shear * s_pin)

    def slope(s):
        rot = quad(lambda t: (s_pin - t) / ei_of_s(t), 0, s, points=[50.0] if s > 50 else None)[0]
        return force * (rot + shear)

    shortening = 0.5 * quad(lambda s: slope(s) ** 2, 0, s_pin, points=[50.0], limit=200)[0]
    return force, s_pin - shortening


def _case(prescribed, **extra):
    return {"length_mm": L, "ei_profile": [[0.0, EI]], "prescribed": prescribed, **extra}


def test_small_tip_displacement_matches_linear_cantilever():
    delta = 0.01 * L
    force, x_tip = _linear_pin(L, lambda s: EI, delta)
    assert force == pytest.approx(3 * EI * delta / L**3, rel=1e-9)
    out = ref.solve_pinned_opensees(_case([{"s_mm": L, "x_mm": x_tip, "y_mm": delta}]), 100)
    r = out["reactions"][0]
    assert out["elements"] == 100
    assert r["fy_N"] == pytest.approx(force, rel=5e-3)  # + sign: support pushes the wire up
    # the axial reaction is EA/L times a 4th-order shortening mismatch: small, not 0.5%-small
    assert abs(r["fx_N"]) < 5e-2 * force
    assert out["base_reaction"]["fy_N"] == pytest.approx(-force, rel=5e-3)
    assert out["seconds"] > 0.0


def test_interior_pin_with_free_tip_and_step_ei_profile():
    """Pin at s=70 on a wire stiff at the base (EI 300 for s<50) and soft towards the tip (8)."""
    profile = [[0.0, 8.0], [50.0, 8.0], [50.0 + 1e-6, 300.0]]  # distance from the tip

    def ei_of_s(s):
        return 300.0 if s < 50.0 else 8.0

    delta = -0.3
    force, x_pin = _linear_pin(70.0, ei_of_s, delta)
    case = {"length_mm": L, "ei_profile": profile,
            "prescribed": [{"s_mm": 70.0, "x_mm": x_pin, "y_mm": delta}]}
    out = ref.solve_pinned_opensees(case, 100)
    r = out["reactions"][0]
    assert r["s_mm"] == 70.0
    assert r["fy_N"] == pytest.approx(force, rel=5e-3)
    assert r["fy_N"] < 0.0
    assert r["f_N"] == pytest.approx(np.hypot(r["fx_N"], r["fy_N"]))


def test_timoshenko_shear_flexibility_in_linear_range():
    kga = 0.03  # shear flexibility L/kGA equal to the bending flexibility L^3/(3 EI)
    delta = 0.01 * L
    force, x_tip = _linear_pin(L, lambda s: EI, delta, kga=kga)
    assert force == pytest.approx(delta / (L**3 / (3 * EI) + L / kga), rel=1e-9)
    case = _case([{"s_mm": L, "x_mm": x_tip, "y_mm": delta}], kga_N=kga)
    out = ref.solve_pinned_opensees(case, 100)
    assert out["reactions"][0]["fy_N"] == pytest.approx(force, rel=5e-3)


def _elastica_tip(alpha):
    """Tip (x/L, y/L) of an inextensible cantilever under a fixed transverse tip load.

    alpha = P L^2 / EI. With k^2 = (1 + sin theta_tip)/2 and sin(phi1) = 1/(k sqrt 2):
    sqrt(alpha) = K(k) - F(phi1, k), x/L = sqrt(2 sin theta_tip / alpha),
    y/L = 1 - 2/sqrt(alpha) (E(k) - E(phi1, k))   (scipy uses m = k^2).
    """

    def phi1(k):
        return np.arcsin(1.0 / (k * np.sqrt(2.0)))

    k = brentq(lambda k: ellipk(k * k) - ellipkinc(phi1(k), k * k) - np.sqrt(alpha),
               1 / np.sqrt(2) + 1e-12, 1 - 1e-12)
    sin_tip = 2 * k * k - 1
    x = np.sqrt(2 * sin_tip / alpha)
    y = 1 - 2 / np.sqrt(alpha) * (ellipe(k * k) - ellipeinc(phi1(k), k * k))
    return x, y


def test_large_deflection_matches_elastica():
    """Impose the alpha=2 elastica tip; the pin must supply exactly the load P, (0, +P)."""
    alpha = 2.0
    x, y = _elastica_tip(alpha)
    assert (x, y) == pytest.approx((0.83936, 0.49346), abs=1e-4)  # Bisshopp & Drucker table
    p_n = alpha * EI / L**2
    case = _case([{"s_mm": L, "x_mm": x * L, "y_mm": y * L}], ea_N=1e9)
    out = ref.solve_pinned_opensees(case, 100)
    r = out["reactions"][0]
    assert r["fy_N"] == pytest.approx(p_n, rel=5e-3)
    assert abs(r["fx_N"]) < 5e-3 * p_n
    base = out["base_reaction"]
    assert base["fy_N"] == pytest.approx(-p_n, rel=5e-3)
    assert base["m_Nmm"] == pytest.approx(-p_n * x * L, rel=5e-3)  # clamp balances P about base


def test_mesh_has_nodes_at_prescribed_points_and_requested_count():
    s = ref.mesh_stations(250.0, [60.0, 123.4, 250.0], 100)
    assert len(s) - 1 == 100
    for sp in (0.0, 60.0, 123.4, 250.0):
        assert np.min(np.abs(s - sp)) == 0.0
    assert np.all(np.diff(s) > 0)
    assert np.diff(s).max() < 1.5 * np.diff(s).min()


def test_rejects_rest_curvature_but_accepts_zero():
    pin = [{"s_mm": L, "x_mm": L, "y_mm": 0.0}]
    with pytest.raises(ValueError):
        ref.solve_pinned_opensees(_case(pin, rest_curvature=[[0, 0.05], [15, 0.0]]), 10)
    out = ref.solve_pinned_opensees(_case(pin, rest_curvature=[[0, 0.0]]), 10)
    assert out["reactions"][0]["f_N"] == pytest.approx(0.0, abs=1e-9)


def _forward_positions(length_mm, profile, loads, n_el, ea_N=2.49e4, steps=50):
    """Plain OpenSees FORCE-controlled solve on a uniform mesh; returns pin positions."""
    ops = ref.load_opensees()
    ops.wipe()
    ops.model("basic", "-ndm", 2, "-ndf", 3)
    s = np.linspace(0.0, length_mm, n_el + 1)
    for k, sk in enumerate(s):
        ops.node(k + 1, float(sk), 0.0)
    ops.fix(1, 1, 1, 1)
    ops.geomTransf("Corotational", 1)
    d, ei = np.asarray(profile, float).T
    for k in range(n_el):
        ei_k = float(np.interp(length_mm - 0.5 * (s[k] + s[k + 1]), d, ei))
        ops.element("elasticBeamColumn", k + 1, k + 1, k + 2, ea_N, 1.0, ei_k, 1)
    ops.timeSeries("Linear", 1)
    ops.pattern("Plain", 1, 1)
    tags = [int(round(ld["s_mm"] / length_mm * n_el)) + 1 for ld in loads]
    for tag, ld in zip(tags, loads, strict=True):
        ops.load(tag, ld["fx_N"], ld["fy_N"], 0.0)
    ops.constraints("Plain")
    ops.numberer("RCM")
    ops.system("BandGeneral")
    ops.test("NormDispIncr", 1e-11, 100)
    ops.algorithm("Newton")
    ops.integrator("LoadControl", 1.0 / steps)
    ops.analysis("Static")
    assert ops.analyze(steps) == 0
    out = [[ops.nodeCoord(t, i) + ops.nodeDisp(t, i) for i in (1, 2)] for t in tags]
    ops.wipe()
    return out


def test_multi_point_round_trip_recovers_applied_loads():
    """Pins placed where known loads deflect the wire (~180 deg of turning) must return them."""
    profile = [[0.0, 8.0], [150.0, 300.0]]
    loads = [{"s_mm": 150.0, "fx_N": -0.05, "fy_N": 0.25},
             {"s_mm": 80.0, "fx_N": 0.0, "fy_N": -0.3},  # not sorted by s on purpose
             {"s_mm": 250.0, "fx_N": -0.01, "fy_N": -0.02},
             {"s_mm": 210.0, "fx_N": 0.0, "fy_N": 0.05}]
    xy = _forward_positions(250.0, profile, loads, 200)
    case = {"length_mm": 250.0, "ei_profile": profile,
            "prescribed": [{"s_mm": ld["s_mm"], "x_mm": p[0], "y_mm": p[1]}
                           for ld, p in zip(loads, xy, strict=True)]}
    out = ref.solve_pinned_opensees(case, 200)
    assert [r["s_mm"] for r in out["reactions"]] == [ld["s_mm"] for ld in loads]
    for r, ld in zip(out["reactions"], loads, strict=True):  # the pins now supply the loads
        assert r["fx_N"] == pytest.approx(ld["fx_N"], abs=1e-5)
        assert r["fy_N"] == pytest.approx(ld["fy_N"], abs=1e-5)

"""Phantom geometry against known truth: anatomical sizes, connectivity, the lumen mask, the
outline and the signed distance of synthetic tubes with an analytic distance."""

import numpy as np
import pytest

from lumenforce.errors import LumenForceError
from lumenforce.sim.phantom import (
    Phantom,
    PhantomError,
    UnknownPhantomError,
    Vessel,
    inside_lumen,
    lumen_mask,
    signed_distance,
    wall_polylines_mm,
    walls_mm,
    which_vessel,
)
from lumenforce.sim.phantom_library import PHANTOMS, arclength, get_phantom

NAMES = ["descending-aorta", "arch", "ascending-aorta", "bct", "rsa", "rcca", "lcca", "lsa"]
DIAMETER_MM = {"descending-aorta": (25, 30), "arch": (25, 30), "ascending-aorta": (25, 30),
               "bct": (11, 13), "rsa": (8, 10), "lsa": (8, 10), "rcca": (6, 8), "lcca": (6, 8)}


def tube(centerline, radius):
    c = np.asarray(centerline, dtype=float)
    v = Vessel("tube", c, np.full(len(c), radius), None)
    return Phantom("tube", (v,), "tube", c[0], (c[1] - c[0]) / np.hypot(*(c[1] - c[0])))


def alone(vessel):
    """A one-vessel phantom of vessel on its own."""
    v = Vessel(vessel.name, vessel.centerline_mm, vessel.radius_mm, None)
    return Phantom("alone", (v,), v.name, v.centerline_mm[0], (0.0, -1.0))


def straight(length=100.0, radius=5.0):
    x = np.arange(0.0, length + 1e-9, 0.5)
    return tube(np.column_stack([x + 20.0, np.full_like(x, 30.03)]), radius)


def arc(bend=30.0, radius=5.0, center=(60.0, 60.0)):
    a = np.linspace(0.0, np.pi, int(np.pi * bend / 0.5) + 1)
    return tube(np.column_stack([center[0] + bend * np.cos(a), center[1] + bend * np.sin(a)]),
                radius)


@pytest.fixture(params=sorted(PHANTOMS))
def phantom(request):
    return get_phantom(request.param)


def test_names_and_unknown_phantom():
    assert {"aortic-arch", "bovine-arch"} <= set(PHANTOMS)
    for ph in PHANTOMS.values():
        assert [v.name for v in ph.vessels] == NAMES
    with pytest.raises(UnknownPhantomError, match="aortic-arch") as err:
        get_phantom("no-such-arch")
    assert isinstance(err.value, LumenForceError)
    assert "no-such-arch" in str(err.value)


def test_lcca_parent_differs():
    assert get_phantom("aortic-arch").vessel("lcca").parent == "arch"
    assert get_phantom("bovine-arch").vessel("lcca").parent == "bct"
    for ph in PHANTOMS.values():
        assert ph.vessel("rsa").parent == ph.vessel("rcca").parent == "bct"
        assert ph.vessel("bct").parent == ph.vessel("lsa").parent == "arch"


def test_sizes_and_frame(phantom):
    for v in phantom.vessels:
        lo, hi = DIAMETER_MM[v.name]
        assert lo <= 2 * v.radius_mm.min() and 2 * v.radius_mm.max() <= hi, v.name
        step = np.hypot(*np.diff(v.centerline_mm, axis=0).T)
        assert np.all(np.abs(step - 0.5) < 0.05), v.name
    outline = np.vstack(wall_polylines_mm(phantom))
    assert np.all(outline.min(axis=0) > 5.0)  # margins
    assert np.all(outline.max(axis=0) < [384.0 - 5.0, 216.0 - 5.0])
    desc, asc = phantom.vessel("descending-aorta"), phantom.vessel("ascending-aorta")
    arch = phantom.vessel("arch")
    width = (desc.centerline_mm[:, 0] + desc.radius_mm).max() - \
        (asc.centerline_mm[:, 0] - asc.radius_mm).min()
    assert 80.0 <= width <= 100.0
    height = (arch.centerline_mm[:, 1].max() - (arch.centerline_mm[:, 1] - arch.radius_mm).min())
    assert 30.0 <= height <= 80.0


def test_branches_start_inside_parent(phantom):
    for v in phantom.vessels:
        if v.parent is not None:
            parent = phantom.vessel(v.parent)
            sub = alone(parent)
            assert inside_lumen(sub, v.centerline_mm[:1])[0], v.name
            assert signed_distance(sub, v.centerline_mm[:1])[0][0] < -0.5 * v.radius_mm[0]


def test_access_point(phantom):
    p = phantom.access_point_mm
    assert phantom.access_vessel == "descending-aorta"
    assert which_vessel(phantom, p) == "descending-aorta"
    assert p[1] > 216.0 - 30.0
    assert phantom.access_direction[1] < -0.95  # heading up the image
    assert np.hypot(*phantom.access_direction) == pytest.approx(1.0)


def test_which_vessel_along_centerlines(phantom):
    for v in phantom.vessels:
        s = arclength(v.centerline_mm)
        keep = (s > 10.0) & (s < s[-1] - 10.0)  # past the 8 mm overlaps of the aorta
        for p in v.centerline_mm[keep][::5]:
            assert which_vessel(phantom, p) == v.name
    assert which_vessel(phantom, np.array([10.0, 10.0])) is None


def test_ostia_are_open(phantom):
    outline = wall_polylines_mm(phantom)
    for v in phantom.vessels:
        if v.parent is None:
            continue
        parent = phantom.vessel(v.parent)
        sub = alone(parent)
        sd_parent = signed_distance(sub, v.centerline_mm)[0]
        k = int(np.argmax(sd_parent > 0.0))  # where the branch leaves the parent's wall
        p = v.centerline_mm[k]
        d = signed_distance(phantom, p[None])[0][0]
        assert d < -0.8 * v.radius_mm[k], v.name
        wall_d = min(np.hypot(*(run - p).T).min() for run in outline)
        assert wall_d > 0.8 * v.radius_mm[k], v.name


def test_straight_tube_signed_distance():
    ph = straight()
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(30.0, 110.0, 2000), rng.uniform(22.0, 38.0, 2000)])
    d, n = signed_distance(ph, p)
    truth = np.abs(p[:, 1] - 30.03) - 5.0
    assert np.abs(d - truth).max() < 1e-6
    np.testing.assert_allclose(n[:, 1], np.sign(p[:, 1] - 30.03), atol=1e-9)
    # beyond the rounded end cap
    p = np.array([[130.0, 30.0], [120.0 + 3.0, 34.0]])
    d, n = signed_distance(ph, p)
    np.testing.assert_allclose(d, np.hypot(p[:, 0] - 120.0, p[:, 1] - 30.03) - 5.0, atol=0.01)


def test_arc_tube_signed_distance_and_normals():
    ph = arc()
    rng = np.random.default_rng(2)
    rho, a = rng.uniform(22.0, 38.0, 3000), rng.uniform(0.2, np.pi - 0.2, 3000)
    p = np.column_stack([60.0 + rho * np.cos(a), 60.0 + rho * np.sin(a)])
    d, n = signed_distance(ph, p)
    truth = np.abs(rho - 30.0) - 5.0
    assert np.abs(d - truth).max() < 0.01
    radial = np.column_stack([np.cos(a), np.sin(a)]) * np.sign(rho - 30.0)[:, None]
    assert np.einsum("ij,ij->i", n, radial).min() > 0.999
    assert (d < 0).sum() == inside_lumen(ph, p).sum()


def test_walls_offset_by_radius():
    ph = arc()
    left, right = walls_mm(ph.vessels[0])
    rho = [np.hypot(*(w - 60.0).T) for w in (left, right)]
    assert sorted([rho[0].mean(), rho[1].mean()]) == pytest.approx([25.0, 35.0], abs=1e-4)
    for w in (left, right):
        assert np.abs(signed_distance(ph, w[5:-5])[0]).max() < 1e-3


def test_mask_area_straight_tube():
    ph = straight(100.0, 5.0)
    mask = lumen_mask(ph, 0.1, size_px=(600, 1500))
    area = (mask == 255).sum() * 0.01
    assert area == pytest.approx(2 * 5.0 * 100.0 + np.pi * 25.0, rel=0.003)
    assert set(np.unique(mask)) == {0, 255}


def test_mask_matches_signed_distance(phantom):
    mm_per_px = 1.0
    mask = lumen_mask(phantom, mm_per_px, size_px=(216, 384))
    rows, cols = np.mgrid[0:216, 0:384]
    p = np.column_stack([cols.ravel(), rows.ravel()]) * mm_per_px
    d = signed_distance(phantom, p)[0]
    clear = np.abs(d) > mm_per_px
    assert np.array_equal((mask.ravel() == 255)[clear], d[clear] < 0.0)
    # union area below the sum of tube areas (overlaps), but not by much
    tubes = sum(2 * v.radius_mm.mean() * arclength(v.centerline_mm)[-1]
                + np.pi * v.radius_mm.mean() ** 2 for v in phantom.vessels)
    assert 0.8 * tubes < (mask == 255).sum() * mm_per_px**2 < tubes


def test_offset_origin_mask():
    ph = straight(100.0, 5.0)
    a = lumen_mask(ph, 0.5, size_px=(200, 300))
    b = lumen_mask(ph, 0.5, size_px=(200, 300), origin_mm=(10.0, 5.0))
    assert np.array_equal(a[10:, 20:], b[:-10, :-20])
    with pytest.raises(PhantomError, match="mm_per_px"):
        lumen_mask(ph, 0.0)


def test_bad_vessels_are_rejected():
    with pytest.raises(PhantomError, match="radius"):
        Vessel("v", np.zeros((3, 2)) + np.arange(3)[:, None], np.array([1.0, 0.0, 1.0]))
    with pytest.raises(PhantomError, match="centerline"):
        Vessel("v", np.zeros((3,)), np.ones(3))
    v = Vessel("v", np.column_stack([np.arange(3.0), np.zeros(3)]), np.ones(3))
    with pytest.raises(PhantomError, match="parent"):
        Phantom("p", (Vessel("w", v.centerline_mm, v.radius_mm, "x"),), "w", (0, 0), (1, 0))
    with pytest.raises(PhantomError, match="unit"):
        Phantom("p", (v,), "v", (0, 0), (2, 0))


def test_closed_ends_are_the_branch_tips_and_the_aortic_root():
    from lumenforce.sim.phantom import closed_ends

    for name in ("aortic-arch", "bovine-arch"):
        phantom = get_phantom(name)
        ends = {vessel: point for vessel, point, _ in closed_ends(phantom)}
        assert set(ends) == {"ascending-aorta", "rsa", "rcca", "lcca", "lsa"}
        for vessel, point in ends.items():
            assert np.allclose(point, phantom.vessel(vessel).centerline_mm[-1])

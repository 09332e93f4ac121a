"""WallForceMap: binning along polylines, maxima per bin, reset, rejection of far contacts."""

import numpy as np
import pytest

from lumenforce.core.cf_map import WallForceMap
from lumenforce.errors import FieldError


def _line_map() -> WallForceMap:
    # a 10 mm wall along y = 0 in 1 mm bins: centres at x = 0.5, 1.5, ..., 9.5
    return WallForceMap([np.array([[0.0, 0.0], [10.0, 0.0]])], bin_mm=1.0, max_distance_mm=2.0)


def test_bins_are_spaced_along_the_polyline():
    m = _line_map()
    assert len(m) == 10
    np.testing.assert_allclose(m.centres_mm[:, 0], np.arange(10) + 0.5)
    np.testing.assert_allclose(m.centres_mm[:, 1], 0.0)


def test_each_bin_keeps_its_largest_force_and_counts():
    m = _line_map()
    assert m.maximum() is None
    m.add(2.4, 0.3, 0.10)
    m.add(2.6, -0.2, 0.05)  # same bin (centre 2.5), smaller: the maximum stays 0.10
    m.add(np.array([7.5, 7.6]), np.array([0.1, 0.0]), np.array([0.02, 0.30]))
    points, forces = m.snapshot()
    np.testing.assert_allclose(points, [[2.5, 0.0], [7.5, 0.0]])
    np.testing.assert_allclose(forces, [0.10, 0.30])
    assert m.counts.sum() == 4
    assert m.maximum() == pytest.approx((7.5, 0.0, 0.30))


def test_far_and_non_finite_contacts_are_not_credited():
    m = _line_map()
    assert m.add([5.0, 5.0, np.nan], [3.0, 0.0, 0.0], [0.2, np.inf, 0.1]) == 0
    assert m.rejected == 1  # the one 3 mm away; the non-finite ones are ignored
    assert m.maximum() is None


def test_reset_forgets_everything():
    m = _line_map()
    m.add(1.0, 0.0, 0.5)
    m.reset()
    assert m.maximum() is None and m.snapshot()[0].shape == (0, 2)


def test_from_points_makes_one_bin_per_cell():
    pts = np.array([[0.1, 0.1], [0.3, 0.5], [5.2, 5.2], [5.4, 5.6]])
    m = WallForceMap.from_points(pts, bin_mm=1.0)
    assert len(m) == 2
    np.testing.assert_allclose(sorted(m.centres_mm[:, 0]), [0.2, 5.3])


def test_bad_bin_size_is_named():
    with pytest.raises(FieldError, match="bin_mm"):
        WallForceMap([np.zeros((2, 2))], bin_mm=0.0)

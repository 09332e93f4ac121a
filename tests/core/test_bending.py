"""Three-point bending -> EI profile against synthetic data with a known EI."""

import math

import numpy as np
import pytest

from lumenforce.core.bending import BendingProfile, ei_from_bending, three_point_ei

SPAN = 30.0  # mm, as in the seed paper


def _synthetic(ei_true, spreads, span=SPAN, delta=1.5):
    """Rows whose per-trial EI is ei_true[d] + offset, force from F = 48 EI delta / S^3."""
    pos, sp, force, defl = [], [], [], []
    for d, ei in ei_true.items():
        for off in spreads[d]:
            pos.append(d)
            sp.append(span)
            defl.append(delta)
            force.append(48.0 * (ei + off) * delta / span**3)
    return pos, sp, force, defl


def test_single_row_formula():
    # F = 1 N, S = 30 mm, delta = 2 mm -> EI = 27000 / 96 = 281.25 N mm^2
    assert three_point_ei(30.0, 1.0, 2.0) == pytest.approx(281.25)


def test_recovers_known_mean_and_std():
    ei_true = {0.0: 8.0, 50.0: 40.0, 100.0: 150.0, 150.0: 350.0, 200.0: 350.0}
    # offsets (-a, 0, +a): mean = ei, sample std = a exactly
    spreads = {0.0: (-1.0, 0.0, 1.0), 50.0: (-4.0, 0.0, 4.0), 100.0: (-10.0, 0.0, 10.0),
               150.0: (-20.0, 0.0, 20.0), 200.0: (0.0,)}
    pos, sp, f, dl = _synthetic(ei_true, spreads)
    order = np.random.default_rng(1).permutation(len(pos))  # unsorted, interleaved input
    prof = ei_from_bending(*(np.asarray(c)[order] for c in (pos, sp, f, dl)))
    assert isinstance(prof, BendingProfile)
    np.testing.assert_array_equal(prof.distance_from_tip_mm, [0, 50, 100, 150, 200])
    np.testing.assert_allclose(prof.ei_mean_Nmm2, [8, 40, 150, 350, 350], rtol=1e-12)
    np.testing.assert_allclose(prof.ei_std_Nmm2, [1, 4, 10, 20, 0], rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(prof.n_trials, [3, 3, 3, 3, 1])
    np.testing.assert_allclose(prof.ei_profile(), [[0, 8], [50, 40], [100, 150], [150, 350],
                                                   [200, 350]], rtol=1e-12)
    assert all(type(v) is float for row in prof.ei_profile() for v in row)


def test_asymmetric_trials_std_ddof1():
    # EI trials 10, 12, 17 -> mean 13, sample var ((9 + 1 + 16) / 2) = 13
    spans = [20.0, 30.0, 40.0]  # different spans and deflections, same EI per row
    ei_rows = [10.0, 12.0, 17.0]
    defl = [0.5, 1.0, 2.0]
    force = [48 * e * d / s**3 for e, d, s in zip(ei_rows, defl, spans, strict=True)]
    prof = ei_from_bending([5.0] * 3, spans, force, defl)
    assert prof.ei_mean_Nmm2[0] == pytest.approx(13.0)
    assert prof.ei_std_Nmm2[0] == pytest.approx(math.sqrt(13.0))
    assert prof.n_trials[0] == 3


def test_result_is_read_only():
    prof = ei_from_bending([0.0], [30.0], [0.1], [1.0])
    with pytest.raises(ValueError):
        prof.ei_mean_Nmm2[0] = 1.0
    with pytest.raises(AttributeError):
        prof.n_trials = np.array([2])  # type: ignore[misc]


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (([], [], [], []), "empty"),
        (([0.0, 10.0], [30.0], [0.1, 0.1], [1.0, 1.0]), "mismatched lengths"),
        (([0.0], [0.0], [0.1], [1.0]), "non-positive span_mm"),
        (([0.0], [-30.0], [0.1], [1.0]), "non-positive span_mm"),
        (([0.0], [30.0], [0.0], [1.0]), "non-positive force_N"),
        (([0.0], [30.0], [0.1], [-1.0]), "non-positive deflection_mm"),
        (([float("nan")], [30.0], [0.1], [1.0]), "position_mm: NaN"),
        (([0.0], [30.0], [float("nan")], [1.0]), "force_N: NaN"),
        (([0.0], [30.0], [0.1], [float("inf")]), "deflection_mm: NaN or infinite"),
        (([-1.0], [30.0], [0.1], [1.0]), "negative position_mm"),
        ((["a"], [30.0], [0.1], [1.0]), "position_mm: not numeric"),
        (([[0.0]], [[30.0]], [[0.1]], [[1.0]]), "1-D"),
    ],
)
def test_bad_input_raises_named_value_error(args, match):
    with pytest.raises(ValueError, match=match):
        ei_from_bending(*args)

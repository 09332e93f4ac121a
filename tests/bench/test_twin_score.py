"""The twin bench's scoring on rows whose answer is known by hand."""

import math

import pytest

from lumenforce.bench.twin import pooled, report, score_trial


def _row(frame, x, fn, y=0.0):
    return {"frame": frame, "x_mm": x, "y_mm": y, "fn_N": fn, "f_N": fn}


TRUTH = [_row(0, 0.0, 0.010), _row(0, 20.0, 0.050), _row(1, 0.0, 0.010), _row(1, 20.0, 0.200),
         _row(1, 40.0, 0.004)]  # the last is below 5 mN: not scored
ESTIMATE = [_row(0, 0.5, 0.011), _row(0, 20.0, 0.045), _row(1, 0.2, 0.009),
            _row(1, 26.0, 0.150)]  # 6 mm away: no match
FRAMES = [{"frame": 0, "status": "ok", "max_f_N": 0.045},
          {"frame": 1, "status": "ok", "max_f_N": 0.150}]


def test_bands_recall_bias_and_the_maximal_cf():
    s = score_trial(TRUTH, ESTIMATE, FRAMES)
    assert (s["truth"], s["matched"]) == (4, 3) and s["recall"] == pytest.approx(0.75)
    errors = [0.1, -0.1, -0.1]
    assert s["median"] == pytest.approx(0.1) and s["signed"] == pytest.approx(-0.1)
    assert [b["n"] for b in s["bands"]] == [2, 1, 0]
    assert s["strong"] == pytest.approx(0.1)
    assert s["true_max_N"] == 0.2 and s["est_max_N"] == 0.15
    assert s["max_cf_error"] == pytest.approx(-0.25) and s["max_cf_mm"] == pytest.approx(6.0)
    # jitter: the estimate rose 0.105 N, the truth 0.150 N
    assert s["jitter_p95_N"] == pytest.approx(0.045)
    assert sorted(errors) == sorted(round(e, 6) for e in s["_matches"].rel_error.round(6))


def test_a_suspect_frame_is_no_maximum_and_is_counted():
    frames = [FRAMES[0], {"frame": 1, "status": "suspect", "max_f_N": 0.150}]
    s = score_trial(TRUTH, ESTIMATE, frames)
    assert s["est_max_N"] == 0.045 and s["flagged_frames"] == 1
    assert math.isnan(s["jitter_p95_N"])  # no two counted frames in a row


def test_pooled_figures_and_the_verdicts():
    a = score_trial(TRUTH, ESTIMATE, FRAMES)
    a.update(phantom="p", scenario="s", reached=True, simulate_s=1.0, analyze_s=1.0)
    total = pooled([a, a])
    assert (total["truth"], total["matched"]) == (8, 6)
    lines: list[str] = []
    out = report([a], lines.append)
    assert out["targets"]["recall >= 0.95"] is False
    assert any("NOT met" in line for line in lines)


def test_the_intervals_coverage_and_width_by_band():
    def est(frame, x, f, lo, hi):
        return {**_row(frame, x, f), "f_lo_N": lo, "f_hi_N": hi}

    estimate = [est(0, 0.5, 0.011, 0.008, 0.012),   # holds the true 0.010
                est(0, 20.0, 0.045, 0.040, 0.048),  # misses the true 0.050
                est(1, 0.2, 0.009, math.nan, math.nan),  # no interval: not counted
                est(1, 20.0, 0.150, 0.100, 0.250)]  # holds the true 0.200
    s = score_trial(TRUTH, estimate, FRAMES)
    weak, middle, strong = s["intervals"]["bands"]
    assert (weak["n"], weak["coverage"]) == (1, 1.0)
    assert weak["width"] == pytest.approx(0.004 / 0.011)
    assert (middle["n"], middle["coverage"]) == (1, 0.0)
    assert (strong["n"], strong["coverage"]) == (1, 1.0)
    assert s["intervals"]["all"]["coverage"] == pytest.approx(2 / 3)
    # a suspect frame's intervals are not counted
    suspect = score_trial(TRUTH, estimate, [FRAMES[0], {**FRAMES[1], "status": "suspect"}])
    assert suspect["intervals"]["all"]["n"] == 2
    s.update(phantom="p", scenario="s", reached=True, simulate_s=1.0, analyze_s=1.0)
    lines: list[str] = []
    out = report([s], lines.append)
    assert out["targets"]["90 % intervals hold 85-95 % of true forces in every band"] is False
    assert any("90 % intervals" in line for line in lines)

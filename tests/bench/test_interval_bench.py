"""`lumenforce bench intervals` scores the intervals of the clean scenes against their loads."""

import math

from lumenforce.bench.intervals import run_interval_bench, scene_pairs


def test_the_interval_bench_matches_every_true_contact_and_reports_coverage():
    matches, cost = scene_pairs(draws=1)
    # every true contact of the clean scenes is found, and each has an interval
    assert len(matches.frame) == matches.truth > 0
    assert all(math.isfinite(v) for v in (*matches.estimate_lo_N, *matches.estimate_hi_N))
    assert all(c > 0 for c in cost)
    lines: list[str] = []
    out = run_interval_bench(draws=1, echo=lines.append)
    assert out["all"]["n"] == matches.truth
    assert 0.0 <= out["all"]["coverage"] <= 1.0 and out["all"]["width"] > 0
    assert any("in every band" in line for line in lines)

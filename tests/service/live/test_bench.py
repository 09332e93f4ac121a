"""The service bench runs end to end (tiny: 2 clients, 1 s) and reports its numbers."""

import math

from lumenforce.bench.service import run_service_bench


def test_the_service_bench_measures_latency_and_rates():
    lines: list[str] = []
    result = run_service_bench(lines.append, seconds=1.0, clients=2, repeats=1, warmup_s=1.0)
    assert result["deliveries"] > 0 and math.isfinite(result["p50_ms"])
    assert 0 < result["p50_ms"] <= result["p99_ms"] < 1000
    assert result["loop_fps"] > 0 and result["camera_fps"] == 30.0
    assert any("median of 1" in line for line in lines)

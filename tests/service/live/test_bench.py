"""The service bench runs end to end (tiny: 2 clients, 1 s) and reports its numbers."""

import math

import pytest

from lumenforce.bench.service import run_service_bench


def test_the_service_bench_measures_latency_and_rates():
    lines: list[str] = []
    # the wire 20 mm in before the clients measure (the benchmark's 80 mm is 6 s more of
    # driving at 10 mm/s; it is in the view either way, and driven on towards 200 mm)
    result = run_service_bench(lines.append, seconds=1.0, clients=2, repeats=1, warmup_s=1.0,
                               lo_start_mm=20.0)
    assert result["deliveries"] > 0 and math.isfinite(result["p50_ms"])
    # what it measures is for the benchmark; here: that it measures (a loaded CI machine may
    # be slow, and the camera's rate comes from frame times, 30 up to the last bit)
    assert 0 < result["p50_ms"] <= result["p99_ms"] and math.isfinite(result["p99_ms"])
    assert result["loop_fps"] > 0 and result["camera_fps"] == pytest.approx(30.0)
    # windows without a client, with one and with N, and the ratios the targets are on
    assert sorted(result["by_clients"]) == [0, 1, 2]
    assert result["by_clients"][0]["deliveries"] == 0 and result["by_clients"][0]["loop_fps"] > 0
    assert result["by_clients"][1]["deliveries"] > 0
    assert result["loop_ratio"] == pytest.approx(
        result["loop_fps"] / result["by_clients"][0]["loop_fps"])
    assert result["p99_ratio"] == pytest.approx(
        result["p99_ms"] / result["by_clients"][1]["p99_ms"])
    assert result["blur_ms"] > 0
    assert any("median of 1,  2 clients" in line for line in lines)
    assert any(line.startswith("ratios:") for line in lines)

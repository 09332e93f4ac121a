"""`lumenforce bench analysis` times what the live loop does per frame, on frames it solves."""

from lumenforce.bench.segment import run_analysis_bench


def test_the_analysis_bench_times_solved_frames_against_the_blur():
    lines: list[str] = []
    out = run_analysis_bench(repeats=3, echo=lines.append)
    # the twin's wire touches the wall in these frames, and every frame is solved: the time
    # is of the whole analysis, not of an early exit
    assert out["ok_fraction"] == 1.0 and out["contacts_per_frame"] >= 1.0
    assert out["analysis_ms"] > out["blur_ms"] > 0
    assert out["ratio"] == out["analysis_ms"] / out["blur_ms"]
    assert any("target <= 4" in line for line in lines)
    # the intervals are timed inside the analysis: a part of it, and reported
    assert 0 < out["interval_ms"] < out["analysis_ms"]
    assert any("intervals" in line for line in lines)

"""Trial summaries (Table I/II metrics, consistency) and the per-target report, against
values worked out by hand."""

from __future__ import annotations

import math

import pytest
from sqlalchemy import Engine

from lumenforce.service.storage import Recorder, TrialStore
from lumenforce.service.storage.metrics import consistency_metrics

# frames: t_s, max_f_N, length_mm, deflection_mm, shape_rmse_mm, shape_maxe_mm, sum_fx_N,
# sum_fy_N; the frame at 0.2 s failed (no values)
FRAMES = [
    (0.0, 0.0, 10.0, 1.0, 0.1, 0.3, 3.0, 4.0),
    (0.1, 0.2, 11.0, 2.0, 0.2, 0.5, 1.5, 3.0),
    (0.2, None, None, None, None, None, None, None),
    (0.3, 0.4, 13.0, 3.0, 0.2, 0.4, 0.8, 0.6),
]
# F/T samples: t_s, fx_N, fy_N, fz_N with |F| = 5, 2, 3
RESULTANT = [(0.0, 3.0, 4.0, 0.0), (0.2, 0.0, 0.0, 2.0), (0.4, 1.0, 2.0, 2.0)]


def _record(engine: Engine, store: TrialStore, target: str, frames: list[tuple],
            resultant: list[tuple] | None = None) -> int:
    trial = store.create_trial(target)
    store.start_trial(trial.id)
    with Recorder(engine) as recorder:
        for i, (t, cf, length, defl, rmse, maxe, sx, sy) in enumerate(frames):
            recorder.add_frame(trial.id, {
                "frame": i, "t_s": t, "status": "ok" if cf is not None else "no_convergence",
                "max_f_N": cf, "length_mm": length, "deflection_mm": defl,
                "shape_rmse_mm": rmse, "shape_maxe_mm": maxe, "sum_fx_N": sx, "sum_fy_N": sy})
        for t, fx, fy, fz in resultant or []:
            recorder.add_resultant(trial.id, {"t_s": t, "fx_N": fx, "fy_N": fy, "fz_N": fz,
                                              "tx_Nmm": 0.0, "ty_Nmm": 0.0, "tz_Nmm": 0.0})
    store.stop_trial(trial.id)
    return trial.id


def test_summary_against_hand_values(engine: Engine) -> None:
    store = TrialStore(engine)
    summary = store.summary(_record(engine, store, "RCCA", FRAMES, RESULTANT))
    expected = {
        "frames": 4, "fps": 10.0, "duration_s": 0.4,
        # CF over the frames with a value (0, 0.1, 0.3 s): trapezoids 0.01 + 0.06
        "max_cf_N": 0.4, "cf_time_integral_Ns": 0.07, "mean_cf_N": 0.07 / 0.3,
        "max_length_mm": 13.0, "mean_length_mm": 34.0 / 3, "mean_deflection_mm": 2.0,
        "shape_rmse_mm": math.sqrt((0.01 + 0.04 + 0.04) / 3), "shape_maxe_mm": 0.5,
        # |F| = 5, 2, 3 at 0, 0.2, 0.4 s: trapezoids 0.7 + 0.5
        "resultant_samples": 3, "resultant_max_N": 5.0, "resultant_integral_Ns": 1.2,
        "resultant_mean_N": 3.0,
        # resultant (fx, fy) interpolated: (3, 4), (1.5, 2), (0.5, 1) -> |diff| 0, 1, 0.5
        "consistency_frames": 3, "consistency_mean_N": 0.5, "consistency_max_N": 1.0,
    }
    for key, value in expected.items():
        assert summary[key] == pytest.approx(value, rel=1e-12, abs=1e-12), key
    assert (summary["target"], summary["status"]) == ("RCCA", "stopped")


def test_summary_of_an_empty_trial(engine: Engine) -> None:
    store = TrialStore(engine)
    summary = store.summary(store.create_trial("other").id)
    assert summary["frames"] == 0 and summary["duration_s"] == 0.0
    for key in ("max_cf_N", "mean_cf_N", "cf_time_integral_Ns", "resultant_max_N",
                "resultant_mean_N", "consistency_mean_N", "max_length_mm"):
        assert summary[key] is None, key


def test_consistency_needs_a_resultant_around_the_frame() -> None:
    # frames before / after the F/T samples are not extrapolated; the one inside counts
    out = consistency_metrics([0.0, 1.0, 3.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0],
                              [0.5, 2.0], [0.0, 3.0], [0.0, 0.0])
    # at t = 1: fx = 0 + 3 * (0.5 / 1.5) = 1 -> difference 0
    assert out == {"consistency_frames": 1, "consistency_mean_N": 0.0,
                   "consistency_max_N": 0.0}


def test_report_by_target(engine: Engine) -> None:
    store = TrialStore(engine)
    one = [(0.0, None, None, None, None, None, None, None)]

    def single(cf: float, length: float) -> list[tuple]:
        return [(0.0, cf, length, 0.0, 0.1, 0.2, None, None)]

    rcca = [_record(engine, store, "RCCA", single(cf, 10.0 * k))
            for k, cf in enumerate((0.1, 0.2, 0.6), start=1)]
    lsa = _record(engine, store, "LSA", single(0.25, 50.0))
    store.create_trial("RSA")  # created, never recorded: not in the report
    _record(engine, store, "other", one)
    report = store.report_by_target()
    assert [r["target"] for r in report] == ["RCCA", "LSA", "other"]
    r = report[0]
    assert (r["n_trials"], r["trial_ids"]) == (3, rcca)
    assert r["metrics"]["max_cf_N"]["mean"] == pytest.approx(0.3)
    # sample STD: deviations -0.2, -0.1, 0.3 -> sqrt(0.14 / 2)
    assert r["metrics"]["max_cf_N"]["std"] == pytest.approx(math.sqrt(0.07))
    assert r["metrics"]["max_length_mm"]["mean"] == pytest.approx(20.0)
    assert r["metrics"]["max_length_mm"]["std"] == pytest.approx(10.0)
    assert r["metrics"]["max_cf_N"]["n"] == 3
    assert report[1]["trial_ids"] == [lsa]
    assert report[1]["metrics"]["max_cf_N"] == {"n": 1, "mean": 0.25, "std": None}
    assert report[2]["metrics"]["max_cf_N"] == {"n": 0, "mean": None, "std": None}

"""CSV logs (exact headers, compact cells, rows flushed one by one) and the run summary."""

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lumenforce.analysis.outputs import SUMMARY_KEYS, summarize, write_summary
from lumenforce.io.trial_files import (
    CONTACT_COLUMNS,
    FRAME_COLUMNS,
    CsvLog,
    OutputError,
    format_cell,
)

BACKEND = Path(__file__).resolve().parents[2] / "backend"


def _lines(path):
    return path.read_text(encoding="utf-8").splitlines()


def test_exact_columns():
    assert ",".join(CONTACT_COLUMNS) == ("frame,t_s,contact_id,s_mm,x_mm,y_mm,fx_N,fy_N,f_N,"
                                         "fn_N,ft_N,f_lo_N,f_hi_N")
    assert ",".join(FRAME_COLUMNS) == ("frame,t_s,status,length_mm,tip_x_mm,tip_y_mm,n_contacts,"
                                       "max_f_N,max_stress_MPa,shape_rmse_mm,shape_maxe_mm,seconds")


@pytest.mark.parametrize(("value", "text"), [
    (None, ""), (float("nan"), ""), (np.nan, ""), (3, "3"), (np.int64(7), "7"), (True, "1"),
    (0.1 + 0.2, "0.3"), (1 / 3, "0.3333333333"), (np.float64(2.5), "2.5"), (1e-20, "1e-20"),
    (-12.0, "-12.0"), (float("inf"), "inf"), ("no_wire", "no_wire"),
])
def test_format_cell(value, text):
    assert format_cell(value) == text


def test_rows_are_on_disk_after_each_write(tmp_path):
    path = tmp_path / "frames.csv"
    with CsvLog(path, FRAME_COLUMNS, fsync=True) as log:
        assert _lines(path) == [",".join(FRAME_COLUMNS)]
        log.write({"frame": 0, "t_s": 0.0, "status": "ok", "length_mm": 50.25, "n_contacts": 2,
                   "max_f_N": 0.125, "max_stress_MPa": None, "seconds": float("nan")})
        assert _lines(path)[1] == "0,0.0,ok,50.25,,,2,0.125,,,,"
        log.write([1, 1 / 30, "no_wire"] + [None] * 9)
        assert _lines(path)[2] == "1,0.03333333333,no_wire,,,,,,,,,"
        assert log.rows == 2
    with path.open(encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["ok", "no_wire"]


def test_rows_survive_an_exception_mid_run(tmp_path):
    path = tmp_path / "contacts.csv"
    with pytest.raises(RuntimeError), CsvLog(path, CONTACT_COLUMNS) as log:
        for frame in range(5):
            if frame == 3:
                raise RuntimeError("solver blew up")
            log.write({"frame": frame, "contact_id": 1, "f_N": 0.1 * frame})
    assert len(_lines(path)) == 4


def test_rows_survive_a_killed_process(tmp_path):
    path = tmp_path / "contacts.csv"
    code = ("import os, sys\nfrom lumenforce.io.trial_files import CsvLog, CONTACT_COLUMNS\n"
            "log = CsvLog(sys.argv[1], CONTACT_COLUMNS)\n"
            "log.write({'frame': 0, 'f_N': 0.5})\nlog.write({'frame': 1, 'f_N': 0.25})\n"
            "os._exit(3)  # no close, no buffer flush at exit\n")
    env = {**os.environ, "PYTHONPATH": str(BACKEND)}
    proc = subprocess.run([sys.executable, "-c", code, str(path)], env=env, check=False)
    assert proc.returncode == 3
    assert _lines(path)[1:] == ["0,,,,,,,,0.5,,,,", "1,,,,,,,,0.25,,,,"]


def test_bad_rows_and_paths(tmp_path):
    with CsvLog(tmp_path / "a.csv", ("a", "b")) as log:
        with pytest.raises(KeyError, match="unknown column"):
            log.write({"c": 1})
        with pytest.raises(ValueError, match="expected 2"):
            log.write([1])
    with pytest.raises(OutputError, match="nodir"):
        CsvLog(tmp_path / "nodir" / "a.csv", ("a",))


T = [0.0, 0.1, 0.2, 0.3, 0.4]
CF = [0.1, 0.3, float("nan"), 0.2, 0.0]  # frame 2 failed; frame 4 ok without contact
LENGTH = [100.0, 102.0, None, 104.0, 98.0]
DEFL = [1.0, 2.0, None, 3.0, float("nan")]
RMSE = [0.3, 0.4, None, None, None]
MAXE = [0.5, 0.9, None, 0.7, None]


def test_summary_against_hand_computation(tmp_path):
    s = write_summary(tmp_path / "summary.json", T, CF, LENGTH, DEFL, RMSE, MAXE, fps=10.0,
                      extra={"video": "clip.mp4"})
    assert tuple(s)[: len(SUMMARY_KEYS)] == SUMMARY_KEYS
    # trapezoid over ok frames t = 0, .1, .3, .4: .1*.4/2 + .2*.5/2 + .1*.2/2 = 0.08 N s
    expected = {"frames": 5, "fps": 10.0, "duration_s": 0.5, "max_cf_N": 0.3,
                "cf_time_integral_Ns": 0.08, "mean_cf_N": 0.08 / 0.4, "max_length_mm": 104.0,
                "mean_length_mm": 101.0, "mean_deflection_mm": 2.0,
                "shape_rmse_mm": math.sqrt((0.09 + 0.16) / 2), "shape_maxe_mm": 0.9}
    for key, value in expected.items():
        assert s[key] == pytest.approx(value, rel=1e-12), key
    assert json.loads((tmp_path / "summary.json").read_text(encoding="utf-8")) == s
    assert s["video"] == "clip.mp4"


def test_summary_without_values_gives_nulls(tmp_path):
    nan = [float("nan")] * 3
    s = write_summary(tmp_path / "s.json", [0, 1 / 3, 2 / 3], nan, nan, nan, nan, nan, fps=3)
    assert s["frames"] == 3 and s["duration_s"] == pytest.approx(1.0)
    for key in SUMMARY_KEYS[3:]:
        assert s[key] is None, key
    assert "NaN" not in (tmp_path / "s.json").read_text(encoding="utf-8")


def test_summary_single_ok_frame_and_constant_force():
    s = summarize([0.0, 0.5], [0.2, None], [1, 1], [0, 0], [0, 0], [0, 0], fps=2)
    assert (s["mean_cf_N"], s["cf_time_integral_Ns"]) == (0.2, 0.0)
    s = summarize(np.arange(11) / 10, [0.25] * 11, *[[1.0] * 11] * 4, fps=10)
    assert s["cf_time_integral_Ns"] == pytest.approx(0.25) and s["mean_cf_N"] == pytest.approx(0.25)


def test_summary_length_mismatch():
    with pytest.raises(ValueError, match="length_mm has 1 values, expected 2"):
        summarize([0, 1], [0, 0], [1], [0, 0], [0, 0], [0, 0], fps=1)


def test_suspect_frames_stay_out_of_the_maxima_and_are_counted():
    """A frame whose model missed the measured wire keeps its row but none of its force or
    shape values reach the trial's figures (its 52 mm shape error is no trial maximum)."""
    t = [0.0, 0.1, 0.2, 0.3]
    s = summarize(t, [0.1, 0.9, 0.1, 0.1], [50.0] * 4, [1.0, 9.0, 1.0, 1.0],
                  [0.2, 30.0, 0.2, 0.2], [0.5, 52.6, 0.5, 0.5], fps=10,
                  status=["ok", "suspect", "ok", "ok"])
    assert s["max_cf_N"] == pytest.approx(0.1) and s["shape_maxe_mm"] == pytest.approx(0.5)
    assert s["mean_deflection_mm"] == pytest.approx(1.0)
    assert s["shape_rmse_mm"] == pytest.approx(0.2)
    assert s["cf_time_integral_Ns"] == pytest.approx(0.1 * 0.3)  # bridged over the gap
    assert s["suspect_frames"] == 1 and s["frames"] == 4
    with pytest.raises(ValueError, match="status has 3 values"):
        summarize(t, [0.1] * 4, *[[1.0] * 4] * 4, fps=10, status=["ok"] * 3)

"""The study report: group statistics against numpy, the files it writes, and the per-trial
metrics of an analysed trial folder with an F/T file, computed by hand."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from lumenforce.batch.report import (
    ReportError,
    TrialOutcome,
    trial_metrics,
    write_study_report,
)
from lumenforce.errors import LumenForceError
from lumenforce.io.trial_files import (
    CONTACT_COLUMNS,
    FRAME_COLUMNS,
    RESULTANT_COLUMNS,
    CsvLog,
    format_cell,
)
from lumenforce.service.storage.metrics import SUMMARY_METRICS

SCRIPT_ERROR = "segmentation failed: <script>alert('x')</script> & more"
REPORT_FILES = {"trials.csv", "by_target.csv", "by_guidewire.csv", "study.json",
                "by_target.png", "by_guidewire.png", "index.html"}


def _m(max_cf: float, mean_cf: float, integral: float, resultant: float | None = None,
       rmse: float | None = 0.5) -> dict[str, float | int | None]:
    return {"frames": 100, "max_cf_N": max_cf, "mean_cf_N": mean_cf,
            "cf_time_integral_Ns": integral, "resultant_max_N": resultant,
            "shape_rmse_mm": rmse}


OUTCOMES = (
    TrialOutcome("t1", "RCCA", "stiff-035", "done", metrics=_m(0.30, 0.10, 1.2, 0.8, 0.4)),
    TrialOutcome("t2", "RCCA", "soft-018", "done", metrics=_m(0.50, 0.20, 2.0, 1.1, None)),
    TrialOutcome("t3", "LSA", "stiff-035", "done", metrics=_m(0.20, 0.05, 0.7)),
    TrialOutcome("t4", "LSA", "soft-018", "done", metrics=_m(0.90, 0.40, 3.3, 1.7, 0.6)),
    TrialOutcome("t5", "RCCA", "stiff-035", "done", metrics=_m(0.45, 0.15, 1.9, None, 0.3)),
    TrialOutcome("t6", "RCCA", "soft-018", "failed", error=SCRIPT_ERROR,
                 metrics=_m(99.0, 99.0, 99.0, 99.0, 99.0)),  # must not count
)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _expected(by: str, group: str, metric: str) -> np.ndarray:
    return np.array([o.metrics[metric] for o in OUTCOMES if getattr(o, by) == group
                     and o.status == "done" and o.metrics.get(metric) is not None], float)


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The report of OUTCOMES, written once for the tests that only read it."""
    out = tmp_path_factory.mktemp("batch") / "run" / "study"  # created by the report
    return out, write_study_report(OUTCOMES, out, title="Carotid <study>")


@pytest.mark.parametrize(("by", "groups"), [("target", ["RCCA", "LSA"]),
                                            ("guidewire", ["soft-018", "stiff-035"])])
def test_group_csv_matches_numpy_over_done_trials(report, by, groups):
    out, _ = report
    rows = _rows(out / f"by_{by}.csv")
    assert list(rows[0]) == [by, "metric", "n", "mean", "std"]
    assert [r[by] for r in rows[::len(SUMMARY_METRICS)]] == groups
    assert len(rows) == len(groups) * len(SUMMARY_METRICS)
    for row in rows:
        vals = _expected(by, row[by], row["metric"])
        assert int(row["n"]) == vals.size
        if vals.size:
            assert float(row["mean"]) == pytest.approx(np.mean(vals), rel=1e-9)
        else:
            assert row["mean"] == ""
        if vals.size > 1:
            assert float(row["std"]) == pytest.approx(np.std(vals, ddof=1), rel=1e-9)
        else:
            assert row["std"] == ""
    rcca = {r["metric"]: r for r in rows if r[by] == groups[0]}
    if by == "target":  # t6 (failed, 99 everywhere) is RCCA: counted, it would show here
        assert int(rcca["max_cf_N"]["n"]) == 3 and float(rcca["max_cf_N"]["mean"]) < 1


def test_study_json_counts_groups_and_failures(report):
    out, study = report
    assert json.loads((out / "study.json").read_text()) == study
    assert study["title"] == "Carotid <study>"
    assert study["trials"] == {"total": 6, "done": 5, "failed": 1}
    assert study["failures"] == [{"name": "t6", "error": SCRIPT_ERROR}]
    assert study["metrics"] == list(SUMMARY_METRICS)
    rcca, lsa = study["by_target"]
    assert (rcca["target"], rcca["n_trials"], rcca["done"], rcca["failed"]) == ("RCCA", 4, 3, 1)
    assert rcca["trials"] == ["t1", "t2", "t5", "t6"]
    assert (lsa["target"], lsa["n_trials"], lsa["failed"]) == ("LSA", 2, 0)
    soft = study["by_guidewire"][0]
    assert soft["guidewire"] == "soft-018" and soft["trials"] == ["t2", "t4", "t6"]
    r = soft["metrics"]["resultant_max_N"]
    assert r["n"] == 2 and r["mean"] == pytest.approx(np.mean([1.1, 1.7]))
    assert r["std"] == pytest.approx(np.std([1.1, 1.7], ddof=1))
    assert lsa["metrics"]["shape_rmse_mm"]["std"] == pytest.approx(np.std([0.5, 0.6], ddof=1))
    assert lsa["metrics"]["consistency_mean_N"] == {"n": 0, "mean": None, "std": None}


def test_trials_csv_has_one_row_per_trial(report):
    out, _ = report
    rows = _rows(out / "trials.csv")
    assert list(rows[0]) == ["name", "target", "guidewire", "status", "error",
                             *SUMMARY_METRICS]
    assert [r["name"] for r in rows] == [o.name for o in OUTCOMES]
    for row, o in zip(rows, OUTCOMES, strict=True):
        assert (row["target"], row["guidewire"], row["status"]) == (o.target, o.guidewire,
                                                                    o.status)
        assert row["error"] == (o.error or "")
        for key in SUMMARY_METRICS:
            assert row[key] == format_cell(o.metrics.get(key))
    assert rows[1]["shape_rmse_mm"] == "" and rows[0]["max_cf_N"] == "0.3"


def test_pngs_html_and_no_temporary_files(report):
    out, _ = report
    assert {p.name for p in out.iterdir()} == REPORT_FILES
    for name in ("by_target.png", "by_guidewire.png"):
        data = (out / name).read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n")
        image = cv2.imread(str(out / name))
        assert image is not None and image.shape[:2] == (420, 4 * 420)  # resultant_max_N too
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "<script>" not in page and "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;" in page
    assert "<title>Carotid &lt;study&gt;</title>" in page
    assert 'src="by_target.png"' in page and 'src="by_guidewire.png"' in page
    assert 'href="../t1/summary.json"' in page and "max CF [N]" in page
    assert "6 trials: 5 done, 1 failed" in page
    assert "http://" not in page and "https://" not in page  # self-contained


def test_group_order_unknown_last_and_a_study_without_data(tmp_path):
    outcomes = [TrialOutcome(name, target, "g", "failed", error="boom")
                for name, target in (("a", "unknown"), ("b", "aorta"), ("c", "LSA"),
                                     ("d", "RCCA"), ("e", "other"), ("f", "LCCA"))]
    study = write_study_report(outcomes, tmp_path)
    assert [g["target"] for g in study["by_target"]] == ["RCCA", "LCCA", "LSA", "other",
                                                         "aorta", "unknown"]
    assert all(m["n"] == 0 for g in study["by_target"] for m in g["metrics"].values())
    image = cv2.imread(str(tmp_path / "by_target.png"))  # "no data" panels
    assert image is not None and image.shape[:2] == (420, 3 * 420)  # no resultant panel
    assert study["trials"] == {"total": 6, "done": 0, "failed": 6}


def test_a_rewrite_replaces_the_files(tmp_path):
    out = tmp_path / "study"
    write_study_report(OUTCOMES, out)
    write_study_report(OUTCOMES[:1], out, title="again")
    assert json.loads((out / "study.json").read_text())["trials"]["total"] == 1
    assert len(_rows(out / "trials.csv")) == 1
    assert {p.name for p in out.iterdir()} == REPORT_FILES


def test_an_outcome_with_an_unknown_status_is_refused():
    with pytest.raises(ReportError, match="running"):
        TrialOutcome("x", "RCCA", "g", "running")
    assert issubclass(ReportError, LumenForceError)


# -- trial_metrics ----------------------------------------------------------------------------
FRAMES = [  # source frame numbers 10.., a no_wire frame and a suspect one
    {"frame": 10, "t_s": 0.0, "status": "ok"},
    {"frame": 11, "t_s": 0.1, "status": "ok"},  # no contacts: force sum 0
    {"frame": 12, "t_s": 0.2, "status": "no_wire"},  # no forces: not compared
    {"frame": 13, "t_s": 0.3, "status": "suspect"},  # forces, compared (as the recorder)
    {"frame": 14, "t_s": 0.4, "status": "ok"},
    {"frame": 15, "t_s": 0.5, "status": "ok"},  # after the last F/T sample: not compared
]
CONTACTS = [  # fx_N, fy_N: the wall's force on the wire
    {"frame": 10, "t_s": 0.0, "contact_id": 1, "fx_N": 1.0, "fy_N": -2.0, "f_N": 2.24},
    {"frame": 10, "t_s": 0.0, "contact_id": 2, "fx_N": -4.0, "fy_N": -1.5, "f_N": 4.27},
    {"frame": 13, "t_s": 0.3, "contact_id": 1, "fx_N": 0.25, "fy_N": -0.5, "f_N": 0.56},
    {"frame": 14, "t_s": 0.4, "contact_id": 1, "fx_N": 0.1, "fy_N": 0.2, "f_N": 0.22},
    {"frame": 12, "t_s": 0.2, "contact_id": 9, "fx_N": 50.0, "fy_N": 50.0, "f_N": 70.7},
]
FT = [(0.0, 3.0, 4.0, 0.0), (0.2, 1.0, 2.0, 2.0), (0.4, 0.0, 0.0, 0.5)]  # t_s, fx, fy, fz


def _trial(tmp_path: Path) -> tuple[Path, Path]:
    folder = tmp_path / "t1"
    folder.mkdir()
    (folder / "summary.json").write_text(json.dumps({"frames": 6, "max_cf_N": 4.27}))
    with CsvLog(folder / "frames.csv", FRAME_COLUMNS) as log:
        for row in FRAMES:
            log.write(row)
    with CsvLog(folder / "contacts.csv", CONTACT_COLUMNS) as log:
        for row in CONTACTS:
            log.write(row)
    resultant = tmp_path / "resultant.csv"
    with CsvLog(resultant, RESULTANT_COLUMNS) as log:
        for t, fx, fy, fz in FT:
            log.write({"t_s": t, "fx_N": fx, "fy_N": fy, "fz_N": fz})
    return folder, resultant


def test_trial_metrics_adds_resultant_and_consistency(tmp_path):
    folder, resultant = _trial(tmp_path)
    m = trial_metrics(folder, resultant)
    assert m["frames"] == 6 and m["max_cf_N"] == 4.27  # summary.json kept
    assert m["resultant_samples"] == 3
    assert m["resultant_max_N"] == pytest.approx(5.0)  # |(3, 4, 0)|
    # by hand: estimate on the phantom = -(sum of contact fx, fy); F/T (fx, fy) interpolated
    estimate = {0.0: (3.0, 3.5), 0.1: (0.0, 0.0), 0.3: (-0.25, 0.5), 0.4: (-0.1, -0.2)}
    sensor = {0.0: (3.0, 4.0), 0.1: (2.0, 3.0), 0.3: (0.5, 1.0), 0.4: (0.0, 0.0)}
    diffs = [math.hypot(estimate[t][0] - sensor[t][0], estimate[t][1] - sensor[t][1])
             for t in estimate]
    assert m["consistency_frames"] == 4
    assert m["consistency_mean_N"] == pytest.approx(sum(diffs) / 4)
    assert m["consistency_max_N"] == pytest.approx(max(diffs))


def test_trial_metrics_without_an_ft_file_is_the_summary(tmp_path):
    folder, _ = _trial(tmp_path)
    assert trial_metrics(folder, None) == {"frames": 6, "max_cf_N": 4.27}
    assert trial_metrics(folder, tmp_path / "absent.csv") == {"frames": 6, "max_cf_N": 4.27}


def test_trial_metrics_errors_name_the_file(tmp_path):
    with pytest.raises(ReportError, match="summary.json") as err:
        trial_metrics(tmp_path / "nothing", None)
    assert str(tmp_path / "nothing") in str(err.value)
    folder, resultant = _trial(tmp_path)
    resultant.write_text("t_s,fx_N,fy_N\n0,1,2\n")
    with pytest.raises(ReportError, match=r"resultant\.csv: missing column\(s\) fz_N"):
        trial_metrics(folder, resultant)
    resultant.write_text("t_s,fx_N,fy_N,fz_N\n0,1,2,3\n0.1,1,two,3\n")
    with pytest.raises(ReportError, match=r"resultant\.csv, line 3: fy_N = 'two'"):
        trial_metrics(folder, resultant)
    with pytest.raises(ReportError, match="cannot be read"):
        trial_metrics(folder, tmp_path)  # a folder, not a file
    (folder / "summary.json").write_text("[1, 2]")
    with pytest.raises(ReportError, match="not a JSON object"):
        trial_metrics(folder, None)
    (folder / "summary.json").write_text("{broken")
    with pytest.raises(ReportError, match="cannot be read"):
        trial_metrics(folder, None)


def test_trial_metrics_needs_the_frames_of_the_folder(tmp_path):
    folder, resultant = _trial(tmp_path)
    (folder / "contacts.csv").unlink()
    with pytest.raises(ReportError, match=r"contacts\.csv: cannot be read"):
        trial_metrics(folder, resultant)

"""Comparison with a ground truth: matching by position, normal-force errors, map maxima."""

import json
import subprocess
import sys

import numpy as np
import pytest

from lumenforce.analysis.compare import CompareError, compare_contacts, read_contacts
from lumenforce.io.trial_files import CONTACT_COLUMNS, CsvLog


def rows(frame, points_forces):
    return [{"frame": frame, "x_mm": x, "y_mm": y, "fn_N": f, "f_N": f}
            for x, y, f in points_forces]


def test_errors_over_one_to_one_matches():
    truth = rows(0, [(10.0, 10.0, 0.10), (20.0, 10.0, 0.20)]) + rows(1, [(10.0, 12.0, 0.40)])
    # frame 0: both estimated (+10 %, -30 %), swapped order; frame 1: the estimate is 5 mm off
    estimate = rows(0, [(20.5, 10.0, 0.14), (10.0, 10.4, 0.11)]) + rows(1, [(15.0, 12.0, 0.4)])
    result = compare_contacts(truth, estimate, match_mm=3.0)
    assert result.truth == 3 and result.matched == 2
    assert result.median_rel_error == pytest.approx(0.2)  # median of 0.1 and 0.3
    assert result.median_signed_error == pytest.approx(-0.1)
    assert result.truth_max == (1, 10.0, 12.0, 0.40)
    assert result.estimate_max == (1, 15.0, 12.0, 0.40)
    assert result.max_distance_mm == pytest.approx(5.0)


def test_weak_truth_contacts_are_left_out_and_no_match_gives_nan():
    truth = rows(0, [(0.0, 0.0, 0.0005)])
    result = compare_contacts(truth, rows(0, [(0.0, 0.0, 0.1)]))
    assert result.truth == 0 and result.matched == 0 and np.isnan(result.median_rel_error)


def test_the_cli_reads_contacts_files_and_names_bad_rows(tmp_path):
    for name, f in (("truth.csv", 0.10), ("est.csv", 0.12)):
        with CsvLog(tmp_path / name, CONTACT_COLUMNS) as log:
            log.write({"frame": 3, "t_s": 0.1, "contact_id": 1, "s_mm": 50.0, "x_mm": 1.0,
                       "y_mm": 2.0, "fx_N": 0.0, "fy_N": f, "f_N": f, "fn_N": f, "ft_N": 0.0})
    proc = subprocess.run([sys.executable, "-m", "lumenforce", "compare",
                           str(tmp_path / "truth.csv"), str(tmp_path / "est.csv")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["median_rel_error"] == pytest.approx(0.2)
    (tmp_path / "bad.csv").write_text("frame,x_mm,y_mm,fn_N,f_N\n1,2,3,oops,4\n")
    with pytest.raises(CompareError, match="line 2"):
        read_contacts(tmp_path / "bad.csv")
    with pytest.raises(CompareError, match="cannot be read"):
        read_contacts(tmp_path / "missing.csv")

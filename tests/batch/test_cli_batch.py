"""`lumenforce batch` from the command line: the dashboard link, a line per failed trial, the
summary, and exit status 1 when a trial failed (2 for unusable arguments)."""

from __future__ import annotations

import json
import subprocess
import sys

from .trials import render_trial, write_study


def _batch(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "lumenforce", "batch", *args],
                          capture_output=True, text=True, timeout=600)


def test_the_command_runs_a_study_and_says_what_failed(tmp_path):
    render_trial(tmp_path / "ok", 0, 2)
    study = write_study(tmp_path / "STUDY.toml", [
        {"input": "ok/frames", "config": "ok/trial.toml", "fps": 30.0, "target": "RCCA"},
        {"name": "gone", "input": "ok/frames", "config": "nowhere/trial.toml"}])
    out = tmp_path / "out"
    done = _batch(str(study), "--out", str(out), "--workers", "1")
    assert done.returncode == 1, done.stderr
    assert "Dask dashboard: http://" in done.stderr
    assert "gone: failed:" in done.stderr and "nowhere/trial.toml" in done.stderr
    assert "1 of 2 trials done, 1 failed" in done.stderr
    # the default name is the input's folder: a PNG folder's own name
    assert (out / "frames" / "summary.json").is_file()
    assert json.loads((out / "study" / "study.json").read_text())["trials"]["failed"] == 1
    assert (out / "study" / "index.html").is_file()


def test_unusable_arguments_exit_2_and_name_the_cause(tmp_path):
    study = write_study(tmp_path / "STUDY.toml", [{"input": "a", "config": "a.toml"}])
    both = _batch(str(study), "--out", str(tmp_path / "o"), "--scheduler", "tcp://h:8786",
                  "--workers", "2")
    assert both.returncode == 2 and "--workers sizes the local cluster" in both.stderr
    none = _batch(str(study), "--out", str(tmp_path / "o"), "--workers", "0")
    assert none.returncode == 2 and "--workers must be >= 1" in none.stderr
    (tmp_path / "bad.toml").write_text("[[trial]]\ninput = 3\n")
    bad = _batch(str(tmp_path / "bad.toml"), "--out", str(tmp_path / "o"))
    assert bad.returncode == 2 and "bad.toml: trial[0].input" in bad.stderr

"""`lumenforce simulate`: a recorded twin trial that `lumenforce analyze` accepts as it is, and
whose analysis recovers the simulator's contact forces (the end-to-end target)."""

import csv
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from lumenforce.analysis.config import load_trial_config
from lumenforce.analysis.outputs import CONTACT_COLUMNS


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("twin")
    proc = subprocess.run([sys.executable, "-m", "lumenforce", "simulate", "--phantom",
                           "aortic-arch", "--scenario", "rcca", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out


def test_the_trial_files_are_written_and_consistent(trial):
    shapes = json.loads((trial / "truth_shapes.json").read_text())
    frames = shapes["frames"]
    cap = cv2.VideoCapture(str(trial / "video.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(frames) > 100
    cap.release()
    times = np.array([f["t_s"] for f in frames])
    assert np.allclose(np.diff(times), 1 / 30.0)
    insertion = np.array([f["insertion_mm"] for f in frames])
    assert np.abs(np.diff(insertion)).max() <= 15.0 / 30 + 1e-9  # 15 mm/s at 30 FPS
    rotation = np.array([f["rotation_deg"] for f in frames])
    with (trial / "robot.csv").open() as f:
        robot = list(csv.DictReader(f))
    track_t = np.array([float(r["t_s"]) for r in robot])
    assert np.all(np.diff(track_t) >= 0)
    # the telemetry gives each frame's insertion and rotation
    assert np.allclose(np.interp(times, track_t, [float(r["insertion_mm"]) for r in robot]),
                       insertion, atol=15.0 / 30)
    assert np.allclose(np.interp(times, track_t, [float(r["rotation_deg"]) for r in robot]),
                       rotation, atol=90.0 / 30)
    with (trial / "truth_contacts.csv").open() as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == CONTACT_COLUMNS
    with (trial / "resultant.csv").open() as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t_s"]) for r in rows])
    assert np.allclose(np.diff(t), 1 / 60.0)
    roadmap = cv2.imread(str(trial / "roadmap.png"), cv2.IMREAD_GRAYSCALE)
    assert roadmap.shape == (1080, 1920)


def test_analyze_accepts_the_trial_as_it_is(trial):
    config = load_trial_config(trial / "trial.toml")
    assert config.calibration.mm_per_px == 0.2
    proc = subprocess.run([sys.executable, "-m", "lumenforce", "analyze",
                           str(trial / "video.mp4"), "--config", str(trial / "trial.toml"),
                           "--out", str(trial / "analysis")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    with (trial / "analysis" / "frames.csv").open() as f:
        statuses = [r["status"] for r in csv.DictReader(f)]
    truth = json.loads((trial / "truth_shapes.json").read_text())
    inside = [f["insertion_mm"] > truth["base_offset_mm"] + 5.0 for f in truth["frames"]]
    # once the wire is 5 mm past the analysis window's base it is tracked in every frame
    tracked = [status for status, past in zip(statuses, inside, strict=True) if past]
    assert len(tracked) > 300 and tracked.count("ok") >= 0.98 * len(tracked)
    proc = subprocess.run([sys.executable, "-m", "lumenforce", "compare",
                           str(trial / "truth_contacts.csv"),
                           str(trial / "analysis" / "contacts.csv")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    # the end-to-end target: normal forces within 10 % (median over matched contacts)
    # and the force map's maximum at the same place on the wall (within 5 mm)
    assert result["matched"] > 0.8 * result["truth"] > 100
    assert result["median_rel_error"] <= 0.10
    assert result["max_distance_mm"] <= 5.0


def test_unknown_names_exit_2_naming_them(tmp_path):
    for args, name in ((["--phantom", "hexagon"], "hexagon"), (["--scenario", "iliac"], "iliac")):
        proc = subprocess.run([sys.executable, "-m", "lumenforce", "simulate", *args, "--out",
                               str(tmp_path)], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 2
        assert name in proc.stderr

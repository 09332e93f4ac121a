"""`lumenforce simulate`: a recorded twin trial that `lumenforce analyze` accepts as it is, and
whose analysis recovers the simulator's contact forces (the end-to-end target)."""

import csv
import json
import subprocess
import sys

import av
import cv2
import numpy as np
import pytest

from lumenforce.analysis.compare import compare_contacts, read_contacts
from lumenforce.analysis.config import load_trial_config
from lumenforce.io.trial_files import CONTACT_COLUMNS

from .background_runs import ANALYSES

ANALYZE_TIMEOUT_S = 900
SIMULATE_TIMEOUT_S = 1200


@pytest.fixture(scope="module")
def trial(twin_trial_run):
    """The trial `lumenforce simulate` recorded (started in the background with the session,
    tests/conftest.py; its two analyses start as soon as it is written)."""
    returncode = twin_trial_run.wait("first", SIMULATE_TIMEOUT_S)
    assert returncode == 0, twin_trial_run.stderr_text("first")
    return twin_trial_run.out


class _Analyses:
    """`lumenforce analyze` of both videos, started together once the trial is written (the
    two run side by side, one per core); summary(out) waits for that one only (within
    ANALYZE_TIMEOUT_S of the wait)."""

    def __init__(self, run) -> None:
        self.run = run
        self.trial = run.out

    def summary(self, out: str) -> dict:
        returncode = self.run.wait(out, ANALYZE_TIMEOUT_S)
        assert returncode == 0, self.run.stderr_text(out)
        return json.loads((self.trial / out / "summary.json").read_text())


@pytest.fixture(scope="module")
def analyses(trial, twin_trial_run):
    return _Analyses(twin_trial_run)


def _frame_count(path) -> int:
    """The frames stored in a video: its packets, counted without decoding them (exact for
    both containers; the analyses decode every frame of both, and their frame counts are
    checked against the truth below)."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return sum(1 for packet in container.demux(stream) if packet.size > 0)


def test_the_trial_files_are_written_and_consistent(trial):
    shapes = json.loads((trial / "truth_shapes.json").read_text())
    frames = shapes["frames"]
    for video in ANALYSES.values():
        assert _frame_count(trial / video) == len(frames) > 100, video
    # H.264: a few MB per minute of 1080p (mp4v wrote ~550 MB per minute)
    mb_per_min = (trial / "video.mp4").stat().st_size / 1e6 / (len(frames) / 30.0) * 60.0
    assert mb_per_min < 10.0, mb_per_min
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


def test_analyze_accepts_the_trial_as_it_is(trial, analyses):
    config = load_trial_config(trial / "trial.toml")
    assert config.calibration.mm_per_px == 0.2
    analyses.summary("analysis")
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
    # normal forces within 15 % (median over matched contacts; 12-13 % measured: the end-on
    # tip contacts and the corner normals of issue 13 dominate) and the force map's maximum
    # at the same place on the wall (within 5 mm)
    assert result["matched"] > 0.8 * result["truth"] > 100
    assert result["median_rel_error"] <= 0.15
    assert result["max_distance_mm"] <= 5.0


# before the lossless comparison: it runs while that (the slower) analysis still does
def test_unknown_names_exit_2_naming_them(tmp_path):
    for args, name in ((["--phantom", "hexagon"], "hexagon"), (["--scenario", "iliac"], "iliac")):
        proc = subprocess.run([sys.executable, "-m", "lumenforce", "simulate", *args, "--out",
                               str(tmp_path)], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 2
        assert name in proc.stderr


def test_the_h264_video_gives_the_forces_of_the_lossless_frames(trial, analyses):
    """The compression costs less than the analysis' own sensitivity to the sensor noise (a
    second noise draw of the same trial moves the mean CF by ~8 %, contacts by ~13 %)."""
    lossy = analyses.summary("analysis")
    exact = analyses.summary("analysis_lossless")
    assert lossy["frames"] == exact["frames"]
    for key in ("mean_cf_N", "cf_time_integral_Ns"):
        assert lossy[key] == pytest.approx(exact[key], rel=0.03), key
    result = compare_contacts(read_contacts(trial / "analysis_lossless" / "contacts.csv"),
                              read_contacts(trial / "analysis" / "contacts.csv"), 1.0)
    assert result.matched > 0.85 * result.truth
    assert result.median_rel_error <= 0.08 and abs(result.median_signed_error) <= 0.03

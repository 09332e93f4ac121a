"""End to end: rendered frames of a wire shaped by known loads -> `lumenforce analyze` ->
contact forces compared with the loads that made the shape."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from lumenforce.analysis.run import analyze_video
from lumenforce.sim.load_scenes import SEPARATED_SPECS
from lumenforce.sim.render import RenderStyle, render_frame
from lumenforce.sim.scene import image_scene

from ..support.rendered_trial import write_trial

FRAMES = 4


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def match_errors(rows, truth, tolerance_mm=3.0):
    """Relative force errors of the true contacts (each matched to the detection nearest in
    arc length), recall (true contacts found) and precision (detections that are true)."""
    errors, found_true, true_detections, detected = [], 0, 0, 0
    frames = sorted({int(r["frame"]) for r in rows})
    for frame in frames:
        found = [r for r in rows if int(r["frame"]) == frame]
        s_found = np.array([float(r["s_mm"]) for r in found])
        detected += len(found)
        true_detections += sum(np.min(np.abs(truth[:, 0] - s)) < tolerance_mm for s in s_found)
        for s, _x, _y, fx, fy in truth:
            if len(s_found) and np.min(np.abs(s_found - s)) < tolerance_mm:
                found_true += 1
                best = found[int(np.argmin(np.abs(s_found - s)))]
                f = np.array([float(best["fx_N"]), float(best["fy_N"])])
                errors.append(np.hypot(*(f - (fx, fy))) / np.hypot(fx, fy))
    recall = found_true / (len(truth) * max(len(frames), 1))
    return np.array(errors), recall, true_detections / max(detected, 1)


@pytest.mark.parametrize("spec", SEPARATED_SPECS, ids=lambda spec: f"{len(spec)}-contacts")
def test_forces_from_rendered_frames_match_the_loads(tmp_path, spec):
    scene = image_scene(spec)
    video, config = write_trial(tmp_path, scene, frames=FRAMES)
    summary = analyze_video(video, config, tmp_path / "out", fps=30.0, warn=lambda m: None)
    frames = read_csv(tmp_path / "out" / "frames.csv")
    assert [f["status"] for f in frames] == ["ok"] * FRAMES
    contacts = read_csv(tmp_path / "out" / "contacts.csv")
    errors, recall, precision = match_errors(contacts, scene.truth)
    assert recall >= 0.95 and precision >= 0.95
    assert np.median(errors) <= 0.05, errors
    assert summary["frames"] == FRAMES
    assert summary["max_cf_N"] == pytest.approx(np.hypot(*scene.truth[:, 3:].T).max(), rel=0.1)
    for name in ("summary.json", "cf_tracks.png", "cf_map.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    # the same contacts keep their ids from frame to frame
    ids = {int(r["contact_id"]) for r in contacts}
    assert len(ids) == len(scene.truth)


def _run_side_by_side(commands: list[list[str]], timeout_s: float
                      ) -> list[subprocess.CompletedProcess]:
    """The commands run at the same time (each its own interpreter: their start-ups overlap);
    each one's CompletedProcess (text output), in order."""
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for argv in commands]
    done = []
    try:
        for argv, proc in zip(commands, procs, strict=True):
            out, err = proc.communicate(timeout=timeout_s)
            done.append(subprocess.CompletedProcess(argv, proc.returncode, out, err))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    return done


def test_cli_analyze_with_overlay_and_bad_inputs(tmp_path):
    scene = image_scene(SEPARATED_SPECS[0])
    video, config = write_trial(tmp_path, scene, frames=2)
    out = tmp_path / "out"
    run = [sys.executable, "-m", "lumenforce", "analyze"]
    # a missing video, a non-video file, a config with a bad key: one line, exit status 2
    (tmp_path / "junk.mp4").write_text("not a video")
    bad_config = tmp_path / "bad.toml"
    bad_config.write_text(config.read_text().replace("mm_per_px = 0.2", "mm_per_px = -1"))
    bad = ([str(tmp_path / "none.mp4"), "--config", str(config)],
           [str(tmp_path / "junk.mp4"), "--config", str(config)],
           [str(video), "--config", str(bad_config)])
    # the good run and the three bad ones side by side (each bad one its own --out)
    proc, *refused = _run_side_by_side(
        [[*run, str(video), "--config", str(config), "--out", str(out),
          "--overlay", str(tmp_path / "overlay.mp4"), "--fps", "30"]]
        + [[*run, *args, "--out", str(tmp_path / f"o2-{k}")] for k, args in enumerate(bad)],
        timeout_s=600)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "summary.json").read_text())["frames"] == 2
    cap = cv2.VideoCapture(str(tmp_path / "overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 2
    cap.release()
    for args, proc in zip(bad, refused, strict=True):
        assert proc.returncode == 2, (args, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_a_frame_of_another_size_stops_with_exit_2_and_keeps_the_rows(tmp_path):
    scene = image_scene(SEPARATED_SPECS[0])
    video, config = write_trial(tmp_path, scene, frames=2)
    cv2.imwrite(str(video / "frame_0002.png"), np.zeros((100, 100), np.uint8))
    proc = subprocess.run([sys.executable, "-m", "lumenforce", "analyze", str(video),
                           "--config", str(config), "--out", str(tmp_path / "out"),
                           "--fps", "30"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2
    assert "frame 2" in proc.stderr
    assert len(read_csv(tmp_path / "out" / "frames.csv")) == 2  # the frames before it


def test_frames_without_a_wire_get_their_status_and_the_analysis_goes_on(tmp_path):
    scene = image_scene(SEPARATED_SPECS[0])
    video, config = write_trial(tmp_path, scene, frames=2)
    style = RenderStyle(size_px=scene.size_px)
    empty = render_frame(None, list(scene.walls_px), style, np.random.default_rng(5))
    cv2.imwrite(str(video / "frame_0001.png"), empty)
    analyze_video(video, config, tmp_path / "out", fps=30.0, warn=lambda m: None)
    statuses = [f["status"] for f in read_csv(tmp_path / "out" / "frames.csv")]
    assert statuses == ["ok", "no_wire"]


def test_a_roadmap_showing_the_wire_is_flagged_and_its_outline_is_not_a_wall(tmp_path):
    scene = image_scene(SEPARATED_SPECS[0])
    video, config = write_trial(tmp_path, scene, frames=1)
    config.write_text(config.read_text().replace('roadmap = "roadmap.png"',
                                                 'roadmap = "first_frame"'))
    warnings: list[str] = []
    analyze_video(video, config, tmp_path / "out", fps=30.0, warn=warnings.append)
    assert any("shows a wire" in w for w in warnings)
    # no contact is made up from the wire's own outline in the roadmap
    assert read_csv(tmp_path / "out" / "contacts.csv") == []
    # and with the walls it touches unseen, the free model cannot take the bent wire's
    # shape: the frame says its forces may be wrong instead of reporting none as fact
    frame = read_csv(tmp_path / "out" / "frames.csv")[0]
    assert frame["status"] == "suspect" and float(frame["shape_maxe_mm"]) > 2.0


def test_pinned_contacts_run_through_the_same_pipeline(tmp_path):
    """[model] contact = "pinned": the paper's literal method, on the same frames."""
    scene = image_scene(SEPARATED_SPECS[0])
    video, config = write_trial(tmp_path, scene, frames=2, contact="pinned")
    analyze_video(video, config, tmp_path / "out", fps=30.0, warn=lambda m: None)
    frames = read_csv(tmp_path / "out" / "frames.csv")
    assert {f["status"] for f in frames} <= {"ok", "no_convergence"}
    rows = read_csv(tmp_path / "out" / "contacts.csv")
    assert rows and all(float(r["f_N"]) >= 0 for r in rows)


def test_a_frame_whose_model_misses_the_wire_is_flagged_shown_and_not_counted(tmp_path,
                                                                             monkeypatch):
    """With a shape tolerance no model meets, every frame is "suspect": its contacts are
    written (shown), its message says by how much the model misses, and the summary's force
    and shape figures leave it out."""
    import lumenforce.analysis.pipeline as pipeline

    scene = image_scene(SEPARATED_SPECS[0])
    video, config = write_trial(tmp_path, scene, frames=2)
    monkeypatch.setattr(pipeline, "SHAPE_TOLERANCE_MM", 0.0)
    summary = analyze_video(video, config, tmp_path / "out", fps=30.0, warn=lambda m: None)
    frames = read_csv(tmp_path / "out" / "frames.csv")
    assert [f["status"] for f in frames] == ["suspect", "suspect"]
    assert all(int(f["n_contacts"]) == len(scene.truth) for f in frames)
    assert len(read_csv(tmp_path / "out" / "contacts.csv")) == 2 * len(scene.truth)
    assert summary["suspect_frames"] == 2 and summary["max_cf_N"] is None
    assert summary["shape_maxe_mm"] is None

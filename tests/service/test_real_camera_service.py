"""`lumenforce serve` on a real camera (OpenCV on a recorded video): no digital twin runs when
every device is real, the roadmap and the walls come from the camera, and the published frames
carry the same contacts and forces as `lumenforce analyze` on the same video (matched by their
source_frame, the frame's number in the file)."""

from __future__ import annotations

import csv
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from lumenforce.analysis.run import analyze_video
from lumenforce.devices.dxl_emulator import DxlEmulator
from lumenforce.io.trial_files import trial_toml
from lumenforce.io.video_writer import VideoWriter
from lumenforce.service.app import create_app
from lumenforce.service.auth import Role
from lumenforce.service.config import rig_config_from_dict
from lumenforce.service.runtime import Runtime, RuntimeSetupError, RuntimeStateError
from lumenforce.sim.load_scenes import SEPARATED_SPECS
from lumenforce.sim.render import RenderStyle, render_frame, render_roadmap
from lumenforce.sim.scene import image_scene
from tests.devices.test_ati_cal import cal_xml

WIRE_FRAMES = 8  # after one empty-vessel frame (the roadmap of "first_frame")
CAMERA_FPS = 3.0  # slow enough that a loaded machine analyses every frame it is handed


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A lossless video (an empty-vessel frame, then the wire under known loads with fresh
    camera noise each frame), its trial.toml and `lumenforce analyze`'s contacts.csv."""
    folder = tmp_path_factory.mktemp("recorded")
    scene = image_scene(SEPARATED_SPECS[0], mm_per_px=0.4, size_px=(540, 960))
    style = RenderStyle(size_px=scene.size_px)
    rng = np.random.default_rng(3)
    video = folder / "video.mkv"
    writer = VideoWriter(video, CAMERA_FPS, scene.size_px, lossless=True)
    writer.write(render_roadmap(list(scene.walls_px), style, rng))
    for _ in range(WIRE_FRAMES):
        writer.write(render_frame(scene.wire_px, list(scene.walls_px), style, rng))
    writer.close()
    config = folder / "trial.toml"
    config.write_text(trial_toml(scene.mm_per_px, tuple(scene.base_px), "stiff-035"))
    analyze_video(video, config, folder / "analysis", warn=lambda _m: None)
    return video, config, folder / "analysis" / "contacts.csv"


def _rig(data_dir: Path, video: Path, trial: Path, **sections: dict) -> dict:
    """RIG.toml: the OpenCV camera on the video, the trial's analysis sections."""
    analysis = tomllib.loads(trial.read_text())
    base = {"server": {"data_dir": str(data_dir)},
            "camera": {"driver": "opencv", "source": str(video), "fps": CAMERA_FPS},
            "live": {"jpeg_rate_hz": 0.0}, **analysis}
    for name, values in sections.items():
        base[name] = {**base.get(name, {}), **values}
    return base


def _frames(client: TestClient, token: str, wanted: int, timeout_s: float = 90.0
            ) -> tuple[dict, dict[int, dict]]:
    """The hello and the first frame message of each source frame, until `wanted` frames
    with a wire were seen."""
    seen: dict[int, dict] = {}
    deadline = time.monotonic() + timeout_s
    with client.websocket_connect(f"/ws/live?token={token}") as ws:
        hello = ws.receive_json()
        while time.monotonic() < deadline:
            message = ws.receive_json()
            if message["type"] == "frame":
                seen.setdefault(message["source_frame"], message)
                if sum(1 for m in seen.values() if m["contacts"]) >= wanted:
                    break
    return hello, seen


def _analyzed(contacts_csv: Path) -> dict[int, list[dict[str, float]]]:
    by_frame: dict[int, list[dict[str, float]]] = {}
    with contacts_csv.open() as f:
        for row in csv.DictReader(f):
            by_frame.setdefault(int(row["frame"]), []).append(
                {k: float(row[k]) for k in ("s_mm", "x_mm", "y_mm", "fx_N", "fy_N")})
    return by_frame


def test_serve_on_a_recorded_video_publishes_what_analyze_finds(recorded, tmp_path) -> None:
    video, trial, contacts_csv = recorded
    expected = _analyzed(contacts_csv)
    assert len(expected) == WIRE_FRAMES and 0 not in expected  # frame 0 is the empty vessel
    runtime = Runtime(rig_config_from_dict(_rig(tmp_path / "data", video, trial), environ={}))
    with TestClient(create_app(runtime, frontend_dir=None)) as client:
        assert runtime.settings.roadmap_source == "camera"
        hello, frames = _frames(client, runtime.tokens.token(Role.viewer), 5)
    # the walls are the camera roadmap's segmented boundary, in the image's mm frame
    walls = [np.asarray(line) for line in hello["wall_mm"]]
    assert walls and sum(len(w) for w in walls) > 20
    points = np.vstack(walls)
    assert points.min() >= -1.0 and points[:, 0].max() <= 960 * 0.4 + 1.0
    compared = 0
    for number, message in frames.items():
        if number not in expected:  # the empty-vessel frame again (the file loops)
            assert number == 0 and not message["contacts"]
            continue
        assert message["status"] in ("ok", "suspect")
        got = sorted(message["contacts"], key=lambda c: c["s_mm"])
        want = sorted(expected[number], key=lambda c: c["s_mm"])
        assert len(got) == len(want), (number, got, want)
        for g, w in zip(got, want, strict=True):
            assert g["s_mm"] == pytest.approx(w["s_mm"], abs=0.05)
            assert (g["x_mm"], g["y_mm"]) == pytest.approx((w["x_mm"], w["y_mm"]), abs=0.01)
            # the same frame, the same analysis; warm starts may differ (frames skipped)
            assert g["fx_N"] == pytest.approx(w["fx_N"], rel=1e-3, abs=2e-5)
            assert g["fy_N"] == pytest.approx(w["fy_N"], rel=1e-3, abs=2e-5)
        compared += 1
    assert compared >= 5


def test_every_device_real_starts_no_twin(recorded, tmp_path) -> None:
    video, trial, _ = recorded
    cal = tmp_path / "FT1.cal"
    cal.write_text(cal_xml())
    with DxlEmulator() as emulator:
        data = _rig(tmp_path / "data", video, trial,
                    robot={"driver": "dynamixel", "port": emulator.port},
                    ft_sensor={"driver": "nidaqmx", "calibration_file": str(cal)})
        runtime = Runtime(rig_config_from_dict(data, environ={}))
        runtime.start()
        try:
            assert runtime._twin is None
            with pytest.raises(RuntimeStateError, match="every device of this rig is real"):
                runtime.twin  # noqa: B018 - the property raises
            names = [d["name"] for d in runtime.health()["devices"]]
            assert len(names) == 3
            # a recapture takes a frame the loop receives after the request
            before = runtime.settings.roadmap_unix_s
            answer = runtime.recapture_roadmap()
            assert answer["source"] == "camera" and answer["captured_unix_s"] > before
            assert (answer["height_px"], answer["width_px"]) == (540, 960)
        finally:
            runtime.close()


def test_a_real_camera_needs_the_analysis_sections(recorded, tmp_path) -> None:
    video, trial, _ = recorded
    data = _rig(tmp_path / "data", video, trial)
    del data["base"]
    runtime = Runtime(rig_config_from_dict(data, environ={}))
    with pytest.raises(RuntimeSetupError, match=r"\[base\]: required with camera.driver"):
        runtime.start()
    assert not runtime.started


def test_a_camera_that_gives_no_frame_fails_start_naming_it(recorded, tmp_path, monkeypatch
                                                            ) -> None:
    _, trial, _ = recorded
    monkeypatch.setattr("lumenforce.service.runtime.FIRST_FRAME_TIMEOUT_S", 0.5)
    data = _rig(tmp_path / "data", tmp_path / "missing.mkv", trial)
    runtime = Runtime(rig_config_from_dict(data, environ={}))
    with pytest.raises(RuntimeSetupError, match=r"camera: no frame within 0.5 s .*not found"):
        runtime.start()

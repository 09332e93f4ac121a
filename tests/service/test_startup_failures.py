"""Start-up failures of `lumenforce serve` and offline-tool errors: one line on stderr naming the
cause, exit status 2. One service per data folder: a second one is refused before it touches
anything, and the first keeps recording."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from lumenforce.service.process import ServeProcess, free_port

SMALL_TWIN = "[camera]\nfps = 15\n[simulation]\nmm_per_px = 0.4\n"


def _serve(rig: Path, timeout_s: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lumenforce", "serve", "--config", str(rig)],
                          capture_output=True, text=True, timeout=timeout_s)


def _one_line(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = [line for line in proc.stderr.splitlines() if line.startswith("lumenforce: error")]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


def _rig(tmp_path: Path, data_dir: Path, port: int, name: str = "rig.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'[server]\nport = {port}\ndata_dir = "{data_dir}"\n' + SMALL_TWIN)
    return path


def test_a_second_service_on_the_same_data_dir_is_refused_and_the_first_records_on(tmp_path):
    (tmp_path / "first").mkdir()
    first = ServeProcess(tmp_path / "first", SMALL_TWIN)
    try:
        first.start(timeout_s=120, min_frames=2)
        with first.client("operator") as op:
            trial = op.post("/api/trials", json={"target": "LSA", "guidewire": "g",
                                                 "operator": "o"}).json()
            assert op.post(f"/api/trials/{trial['id']}/start").status_code == 200
        line = _one_line(_serve(_rig(tmp_path, tmp_path / "first" / "data", free_port())))
        assert f"pid {first.proc.pid}" in line and f":{first.port}" in line, line
        assert "in use" in line
        with first.client("operator") as op:  # untouched: still recording, stop works
            assert op.get(f"/api/trials/{trial['id']}").json()["status"] == "recording"
            stopped = op.post(f"/api/trials/{trial['id']}/stop")
            assert stopped.status_code == 200 and stopped.json()["status"] == "stopped"
    finally:
        first.stop()


def test_a_port_in_use_is_one_line(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        line = _one_line(_serve(_rig(tmp_path, tmp_path / "data", port)))
    assert f"127.0.0.1:{port}" in line and "in use" in line
    assert not (tmp_path / "data" / "lumenforce.sqlite").exists()  # nothing was opened


def test_a_file_that_is_not_a_database_is_one_line(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "lumenforce.sqlite").write_bytes(b"this is no database\n" * 200)
    line = _one_line(_serve(_rig(tmp_path, data, free_port())))
    assert "lumenforce.sqlite" in line and "cannot be read" in line


def test_a_data_dir_that_cannot_be_made_is_one_line(tmp_path):
    blocker = tmp_path / "plain-file"
    blocker.write_text("not a folder")
    line = _one_line(_serve(_rig(tmp_path, blocker / "data", free_port())))
    assert "data_dir" in line and "plain-file" in line


def test_a_damaged_database_is_refused_at_start(tmp_path):
    from lumenforce.service.storage import TrialStore, open_database

    data = tmp_path / "data"
    url = f"sqlite:///{data / 'lumenforce.sqlite'}"
    engine = open_database(url)
    store = TrialStore(engine)
    for _ in range(200):
        store.create_trial("RCCA", notes="x" * 2000)
    engine.dispose()
    path = data / "lumenforce.sqlite"
    raw = bytearray(path.read_bytes())
    raw[8192:8192 + 8192] = b"\xa5" * 8192  # pages overwritten mid-file
    path.write_bytes(bytes(raw))
    line = _one_line(_serve(_rig(tmp_path, data, free_port())))
    assert "lumenforce.sqlite" in line and ("damaged" in line or "cannot be read" in line)


def _avi(path: Path, n: int) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 25.0, (160, 120),
                             False)
    for k in range(n):
        image = np.full((120, 160), 110, np.uint8)
        image[:, 10 + k:14 + k] = 20
        writer.write(image)
    writer.release()


def _trial_toml(tmp_path: Path) -> Path:
    config = tmp_path / "trial.toml"
    config.write_text('[calibration]\nmm_per_px = 0.5\n[base]\npoint_px = [2.0, 60.0]\n'
                      '[guidewire]\nprofile = "stiff-035"\n')
    return config


def test_analyze_warns_of_a_truncated_video_and_records_it(tmp_path):
    _avi(tmp_path / "full.avi", 60)
    data = (tmp_path / "full.avi").read_bytes()
    (tmp_path / "cut.avi").write_bytes(data[: len(data) // 3])
    proc = subprocess.run([sys.executable, "-m", "lumenforce", "analyze",
                           str(tmp_path / "cut.avi"), "--config", str(_trial_toml(tmp_path)),
                           "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "could be decoded" in proc.stderr and "of the 60 frames" in proc.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["truncated"] is True and summary["frames_declared"] == 60
    assert 0 < summary["frames_decoded"] < 60


def test_analyze_into_an_existing_file_is_one_line(tmp_path):
    _avi(tmp_path / "v.avi", 5)
    (tmp_path / "out").write_text("a file, not a folder")
    proc = subprocess.run([sys.executable, "-m", "lumenforce", "analyze",
                           str(tmp_path / "v.avi"), "--config", str(_trial_toml(tmp_path)),
                           "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300)
    assert "exists and is not a folder" in _one_line(proc)


def test_a_too_large_kernel_in_trial_toml_is_refused_before_any_work(tmp_path):
    _avi(tmp_path / "v.avi", 5)
    config = _trial_toml(tmp_path)
    config.write_text(config.read_text() + "[segmentation]\nblur_ksize = 2001\n")
    proc = subprocess.run([sys.executable, "-m", "lumenforce", "analyze",
                           str(tmp_path / "v.avi"), "--config", str(config),
                           "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=60)
    assert "segmentation.blur_ksize: must be odd and in [1, 31] px, got 2001" in _one_line(proc)


def test_an_unreachable_database_is_one_line_naming_it(tmp_path):
    """PostgreSQL refusing the connection: the driver's message spans two lines and SQLAlchemy
    appends a link; the service says it on one line, with the URL."""
    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        dead_port = probe.getsockname()[1]
    rig = _rig(tmp_path, tmp_path / "data", free_port())
    url = f"postgresql://nobody@127.0.0.1:{dead_port}/none"
    rig.write_text(rig.read_text().replace("[server]\n", f'[server]\ndatabase_url = "{url}"\n'))
    line = _one_line(_serve(rig))
    assert f"127.0.0.1:{dead_port}" in line and "upgrade to head failed" in line, line
    assert "sqlalche.me" not in line

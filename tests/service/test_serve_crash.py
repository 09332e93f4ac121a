"""`lumenforce serve` killed mid-recording: at the next start the trial is marked interrupted
and its data up to the last second before the kill is there (the whole stack, real process)."""

import csv
import io
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

TOKENS = {"viewer": "viewer-token-0123456789", "operator": "operator-token-0123456789",
          "researcher": "researcher-token-0123456789"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rig(tmp_path: Path, port: int) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(f"""
[server]
port = {port}
data_dir = "data"
[camera]
fps = 15
[simulation]
mm_per_px = 0.4
[auth]
viewer_token = "{TOKENS['viewer']}"
operator_token = "{TOKENS['operator']}"
researcher_token = "{TOKENS['researcher']}"
""")
    return path


def _serve(rig: Path) -> subprocess.Popen[str]:
    with (rig.parent / "serve.log").open("a") as log:  # the child keeps its own descriptor
        return subprocess.Popen([sys.executable, "-m", "lumenforce", "serve", "--config",
                                 str(rig)], stdout=subprocess.DEVNULL, stderr=log, text=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _client(port: int, role: str) -> httpx.Client:
    return httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10.0,
                        headers={"Authorization": f"Bearer {TOKENS[role]}"})


def _wait_up(proc: subprocess.Popen[str], port: int, log: Path,
             timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    with _client(port, "viewer") as client:
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                pytest.fail(f"serve exited with {proc.returncode}: {log.read_text()}")
            try:
                health = client.get("/api/health")
                if health.status_code == 200 and health.json()["loop"]["frames"] > 5:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.3)
    proc.kill()
    proc.wait(10)
    pytest.fail(f"serve did not come up: {log.read_text()}")


def test_a_killed_service_keeps_the_recorded_data_and_marks_the_trial(tmp_path):
    port = _free_port()
    rig = _rig(tmp_path, port)
    proc = _serve(rig)
    try:
        _wait_up(proc, port, tmp_path / "serve.log")
        with _client(port, "operator") as op:
            trial = op.post("/api/trials", json={"target": "LSA", "guidewire": "stiff-035",
                                                 "operator": "test", "notes": "crash"}).json()
            assert op.post(f"/api/trials/{trial['id']}/start").status_code == 200
            end = time.monotonic() + 3.0
            while time.monotonic() < end:  # hold the insert control (renewing the deadman)
                assert op.post("/api/robot/jog", json={"insertion_mm_s": 10.0,
                                                       "rotation_deg_s": 0.0}).status_code == 200
                time.sleep(0.1)
            time.sleep(1.5)
            robot_t_s = op.get("/api/robot").json()["t_s"]
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    proc = _serve(rig)
    try:
        _wait_up(proc, port, tmp_path / "serve.log")
        with _client(port, "researcher") as researcher:
            info = researcher.get(f"/api/trials/{trial['id']}").json()
            assert info["status"] == "interrupted"
            frames = list(csv.DictReader(io.StringIO(
                researcher.get(f"/api/trials/{trial['id']}/frames.csv").text)))
            robot = list(csv.DictReader(io.StringIO(
                researcher.get(f"/api/trials/{trial['id']}/robot.csv").text)))
        assert len(frames) > 40
        # everything up to a second before the kill was committed
        assert max(float(f["t_s"]) for f in frames) >= robot_t_s - 1.0
        assert max(float(r["t_s"]) for r in robot) >= robot_t_s - 1.0
        assert max(float(r["insertion_mm"]) for r in robot) > 20.0
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)

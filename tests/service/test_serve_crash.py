"""`lumenforce serve` killed mid-recording: at the next start the trial is marked interrupted
and its data up to the last second before the kill is there (the whole stack, real process)."""

import csv
import io
import time

from lumenforce.service.process import ServeProcess

SMALL_TWIN = "[camera]\nfps = 15\n[simulation]\nmm_per_px = 0.4\n"


def test_a_killed_service_keeps_the_recorded_data_and_marks_the_trial(tmp_path):
    service = ServeProcess(tmp_path, SMALL_TWIN)
    try:
        service.start(timeout_s=90.0, min_frames=5)
        with service.client("operator") as op:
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
        service.kill()
        service.start(timeout_s=90.0, min_frames=5)  # the same rig, port and data folder
        with service.client("researcher") as researcher:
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
        service.stop()

"""`lumenforce serve` killed mid-recording: at the next start the trial is marked interrupted
and everything it had committed before the kill is there (the whole stack, real process; the
recorder commits every 0.5 s, tested in tests/service/storage)."""

import csv
import io
import time

from lumenforce.service.process import ServeProcess

# the watchdog's own tests are elsewhere (tests/service/live): here a CI machine's load must not
# stall the monitoring long enough to refuse the jog this test needs to record a moving robot
SMALL_TWIN = ("[camera]\nfps = 15\n[simulation]\nmm_per_px = 0.4\n"
              "[safety]\nmonitor_timeout_s = 3.0\n")


def _newest_t_s(client, trial_id: int, name: str) -> float:
    """The latest t_s of a trial's CSV download (-inf when it has no rows yet)."""
    rows = list(csv.DictReader(io.StringIO(client.get(f"/api/trials/{trial_id}/{name}").text)))
    return max((float(r["t_s"]) for r in rows), default=float("-inf"))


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
                jog = op.post("/api/robot/jog", json={"insertion_mm_s": 10.0,
                                                      "rotation_deg_s": 0.0})
                assert jog.status_code == 200, jog.text
                time.sleep(0.1)  # the dashboard's renewal cadence
            robot_t_s = op.get("/api/robot").json()["t_s"]
        # kill as soon as rows recorded after that instant are in the database (polling)
        with service.client("researcher") as researcher:
            deadline = time.monotonic() + 60.0
            while _newest_t_s(researcher, trial["id"], "robot.csv") < robot_t_s:
                assert time.monotonic() < deadline, "the recorder committed nothing new"
                time.sleep(0.05)  # polling with a deadline
            committed = {name: _newest_t_s(researcher, trial["id"], name)
                         for name in ("frames.csv", "robot.csv")}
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
        # nothing that was committed before the kill is lost
        assert max(float(f["t_s"]) for f in frames) >= committed["frames.csv"]
        assert max(float(r["t_s"]) for r in robot) >= committed["robot.csv"] >= robot_t_s
        assert max(float(r["insertion_mm"]) for r in robot) > 20.0
    finally:
        service.stop()

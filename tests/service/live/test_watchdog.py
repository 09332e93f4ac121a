"""The monitoring watchdog on a fake clock: insertion refused until the first frame, a stall
stops the robot and raises the alarm naming the stage, frames flowing again clear it; and on
the running service, an analysis that hangs is caught while the robot moves."""

from __future__ import annotations

import threading
import time

import pytest

from lumenforce.devices import RobotLimits, SimulatedRobot
from lumenforce.service.jog import JogController, JogStateError
from lumenforce.service.watchdog import MonitorWatchdog

LIMITS = RobotLimits(max_insertion_mm_s=20.0, max_rotation_deg_s=180.0,
                     insertion_accel_mm_s2=50.0, rotation_accel_deg_s2=720.0)


class Clock:
    def __init__(self) -> None:
        self.t_s = 50.0

    def __call__(self) -> float:
        return self.t_s


@pytest.fixture
def parts():
    robot = SimulatedRobot(LIMITS, insertion_mm=100.0)
    jog = JogController(robot, LIMITS, cf_limit_N=0.3, stop_on_limit=True)
    clock = Clock()
    state = {"last": None, "stage": "waiting for a camera frame for 0.0 s"}
    alarms: list[tuple[bool, str]] = []
    watchdog = MonitorWatchdog(lambda: state["last"], lambda: state["stage"], jog,
                               lambda active, message: alarms.append((active, message)),
                               timeout_s=0.5, clock=clock)
    watchdog.start()
    yield robot, jog, clock, state, alarms, watchdog
    watchdog.close()
    jog.close()


def test_insertion_waits_for_the_first_frame(parts):
    robot, jog, clock, state, alarms, watchdog = parts
    with pytest.raises(JogStateError, match="no analysed frame yet"):
        jog.jog(5.0, 0.0)
    jog.jog(-2.0, 10.0)  # retraction and rotation are allowed
    state["last"] = clock.t_s
    assert watchdog.check().ok
    assert jog.jog(5.0, 0.0).insertion_mm_s == 5.0
    assert alarms == []  # the start is no stall


def test_a_stall_stops_the_robot_names_the_stage_and_clears(parts):
    robot, jog, clock, state, alarms, watchdog = parts
    state["last"] = clock.t_s
    watchdog.check()
    jog.jog(8.0, 20.0)
    clock.t_s += 0.5  # exactly the timeout: still fine
    assert watchdog.check().ok and jog.state().jog_active
    state["stage"] = "analysing frame 812 for 0.6 s"
    clock.t_s += 0.1
    verdict = watchdog.check()
    assert not verdict.ok and verdict.frame_age_s == pytest.approx(0.6)
    assert "analysing frame 812" in verdict.message
    assert not jog.state().jog_active and jog.state().insert_blocked
    assert jog.state().command_insertion_mm_s == 0.0
    assert robot.advance(1.0).insertion_mm_s == 0.0  # told to stop: at rest after the ramp
    with pytest.raises(JogStateError, match="monitoring stalled"):
        jog.jog(1.0, 0.0)
    jog.jog(-1.0, 0.0)  # pulling back is allowed
    assert alarms == [(True, verdict.message)]
    watchdog.check()
    assert len(alarms) == 1  # one alarm per stall
    state["last"] = clock.t_s  # frames flow again
    assert watchdog.check().ok
    assert alarms[-1][0] is False and not jog.state().insert_blocked
    jog.jog(2.0, 0.0)
    assert watchdog.stalls == 1


def test_a_stuck_analysis_on_the_service_is_caught_while_the_robot_moves(tmp_path,
                                                                         monkeypatch):
    from fastapi.testclient import TestClient

    from lumenforce.analysis.pipeline import FrameAnalyzer
    from lumenforce.service.app import create_app

    from ..api.conftest import make_runtime, wait_monitoring

    runtime = make_runtime(tmp_path)
    hang, release = threading.Event(), threading.Event()
    real = FrameAnalyzer.analyze

    def analyze(self, *args, **kwargs):
        while hang.is_set():  # the stall the test makes, until it lets go
            release.wait(0.05)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(FrameAnalyzer, "analyze", analyze)
    with TestClient(create_app(runtime, frontend_dir=None)) as client:
        wait_monitoring(runtime)
        op = {"Authorization": f"Bearer {runtime.tokens.token('operator')}"}
        assert client.post("/api/robot/jog", json={"insertion_mm_s": 5.0},
                           headers=op).status_code == 200
        hang.set()
        deadline = time.monotonic() + 30
        while runtime.health()["monitor"]["ok"]:
            assert time.monotonic() < deadline, "the stall was not noticed"
            time.sleep(0.02)  # polling with a deadline
        health = client.get("/api/health", headers=op).json()
        assert health["status"] == "degraded" and not health["monitor"]["ok"]
        assert "analysing frame" in health["monitor"]["stage"]
        assert any(a["kind"] == "monitor" and a["active"] for a in health["alarms"])
        refused = client.post("/api/robot/jog", json={"insertion_mm_s": 5.0}, headers=op)
        assert refused.status_code == 409 and "monitoring stalled" in refused.json()["detail"]
        assert client.get("/api/robot", headers=op).json()["jog_active"] is False
        hang.clear()
        release.set()
        deadline = time.monotonic() + 30
        while not runtime.health()["monitor"]["ok"]:
            assert time.monotonic() < deadline, "the monitor did not recover"
            time.sleep(0.02)  # polling with a deadline
        assert client.post("/api/robot/jog", json={"insertion_mm_s": 5.0},
                           headers=op).status_code == 200
        client.post("/api/robot/stop", headers=op)

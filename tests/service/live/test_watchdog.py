"""The monitoring watchdog on a fake clock: insertion refused until the first frame, a stall
stops the robot and raises the alarm naming the stage, frames flowing again clear it; and on
the running service, an analysis that hangs is caught while the robot moves."""

from __future__ import annotations

import threading
import time

import pytest

from lumenforce.clock import FakeClock
from lumenforce.devices import RobotLimits, SimulatedRobot
from lumenforce.service.jog import JogController, JogStateError
from lumenforce.service.watchdog import MonitorWatchdog

LIMITS = RobotLimits(max_insertion_mm_s=20.0, max_rotation_deg_s=180.0,
                     insertion_accel_mm_s2=50.0, rotation_accel_deg_s2=720.0)


@pytest.fixture
def parts():
    robot = SimulatedRobot(LIMITS, insertion_mm=100.0)
    # the deadman has a clock of its own that stays put: its lapse is not under test here
    jog = JogController(robot, LIMITS, cf_limit_N=0.3, stop_on_limit=True,
                        clock=FakeClock())
    clock = FakeClock(monotonic_s=50.0)
    state = {"last": None, "stage": "waiting for a camera frame for 0.0 s"}
    alarms: list[tuple[bool, str]] = []
    watchdog = MonitorWatchdog(lambda: state["last"], lambda: state["stage"], jog,
                               lambda active, message: alarms.append((active, message)),
                               timeout_s=0.5, period_s=0.05, clock=clock)
    watchdog.start()
    clock.wait_for_sleepers(1)  # the watchdog thread waits for its first period
    yield robot, jog, clock, state, alarms, watchdog
    watchdog.close()
    jog.close()


def step(clock: FakeClock, dt_s: float) -> None:
    """Move the watchdog's clock on and let its thread look (once) and park again."""
    clock.advance(dt_s)
    clock.wait_for_sleepers(1)


def test_insertion_waits_for_the_first_frame(parts):
    robot, jog, clock, state, alarms, watchdog = parts
    with pytest.raises(JogStateError, match="no analysed frame yet"):
        jog.jog(5.0, 0.0)
    jog.jog(-2.0, 10.0)  # retraction and rotation are allowed
    step(clock, 0.05)
    assert not watchdog.state.ok and "first analysed frame" in watchdog.state.message
    with pytest.raises(JogStateError, match="no analysed frame yet"):
        jog.jog(5.0, 0.0)
    state["last"] = clock.monotonic()
    step(clock, 0.05)  # the thread sees the first frame
    assert watchdog.state.ok
    assert jog.jog(5.0, 0.0).insertion_mm_s == 5.0
    assert alarms == []  # the start is no stall


def test_no_first_frame_within_the_timeout_is_a_stall(parts):
    robot, jog, clock, state, alarms, watchdog = parts
    step(clock, 0.5)  # exactly the timeout since the start: waiting, no alarm
    assert alarms == [] and watchdog.stalls == 0
    step(clock, 0.05)
    assert watchdog.stalls == 1 and alarms[0][0] is True
    assert "no analysed frame yet" in alarms[0][1] and watchdog.state.frame_age_s is None


def test_a_stall_stops_the_robot_names_the_stage_and_clears(parts):
    robot, jog, clock, state, alarms, watchdog = parts
    state["last"] = clock.monotonic()
    assert watchdog.check().ok  # a look of the test's own, while the thread is parked
    jog.jog(8.0, 20.0)
    step(clock, 0.5)  # exactly the timeout: still fine
    assert watchdog.state.ok and jog.state().jog_active
    state["stage"] = "analysing frame 812 for 0.6 s"
    step(clock, 0.1)  # the watchdog thread catches the stall on its own
    verdict = watchdog.state
    assert not verdict.ok and verdict.frame_age_s == pytest.approx(0.6)
    assert "analysing frame 812" in verdict.message
    assert not jog.state().jog_active and jog.state().insert_blocked
    assert jog.state().command_insertion_mm_s == 0.0
    assert robot.advance(1.0).insertion_mm_s == 0.0  # told to stop: at rest after the ramp
    with pytest.raises(JogStateError, match="monitoring stalled"):
        jog.jog(1.0, 0.0)
    jog.jog(-1.0, 0.0)  # pulling back is allowed
    assert alarms == [(True, verdict.message)]
    step(clock, 0.05)
    assert len(alarms) == 1  # one alarm per stall
    state["last"] = clock.monotonic()  # frames flow again
    step(clock, 0.05)
    assert watchdog.state.ok
    assert alarms[-1][0] is False and not jog.state().insert_blocked
    jog.jog(2.0, 0.0)
    assert watchdog.stalls == 1


def test_a_stuck_analysis_on_the_service_is_caught_while_the_robot_moves(tmp_path,
                                                                         monkeypatch):
    from fastapi.testclient import TestClient

    from lumenforce.analysis.pipeline import FrameAnalyzer
    from lumenforce.service.app import create_app

    from ..api.conftest import make_runtime, wait_monitoring

    # the stall is patched into this interpreter: the analysis runs in the loop's thread
    runtime = make_runtime(tmp_path, live={"analysis": "thread"})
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

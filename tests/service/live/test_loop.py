"""LiveLoop on the twin: frames, F/T and robot messages, recording, CF alarm, device errors;
and on a fake clock: the device worker's rates and the camera's retries, without sleeping."""

import json
import threading
import time

import numpy as np
import pytest

from lumenforce.clock import FakeClock
from lumenforce.devices import SimulatedRobot
from lumenforce.devices.protocols import DeviceError, DeviceStatus
from lumenforce.service.config import rig_config_from_dict
from lumenforce.service.hub import Hub
from lumenforce.service.loop import LiveLoop, analyzer_factory
from lumenforce.service.twin_rig import make_twin, twin_trial_config

CONFIG = rig_config_from_dict({"simulation": {"mm_per_px": 0.2}}, environ={})


class FakeRecorder:
    """The Recorder's add methods (H1), keeping the rows."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, dict, list]] = []
        self.resultant: list[tuple[int, dict]] = []
        self.robot: list[tuple[int, dict]] = []
        self.images: list[tuple[int, int, dict]] = []

    def add_frame(self, trial_id, frame_row, contacts):
        self.frames.append((trial_id, frame_row, contacts))

    def add_resultant(self, trial_id, row):
        self.resultant.append((trial_id, row))

    def add_robot(self, trial_id, row):
        self.robot.append((trial_id, row))

    def add_image(self, trial_id, frame, message_json):
        self.images.append((trial_id, frame, json.loads(message_json)))


class FlakyCamera:
    """The twin's camera, failing its first `failures` grabs."""

    def __init__(self, camera, failures: int) -> None:
        self.camera, self.failures = camera, failures
        self.fps, self.size_px = camera.fps, camera.size_px

    def grab(self):
        if self.failures > 0:
            self.failures -= 1
            raise DeviceError("USB camera unplugged (test)")
        return self.camera.grab()

    def wait_frame(self, timeout_s):
        return self.camera.wait_frame(timeout_s)

    def captured_unix_s(self, frame):
        return self.camera.captured_unix_s(frame)

    def status(self):
        return self.camera.status()


@pytest.fixture(scope="module")
def twin():
    t = make_twin(CONFIG, insertion_mm=150.0)
    yield t
    t.close()


async def _collect_until(hub: Hub, done, timeout_s: float = 120.0) -> list[dict]:
    """The hub's messages from now until done(messages) holds (polled as they arrive); fail
    naming the deadline if it never does."""
    out: list[dict] = []
    async with hub.subscribe() as sub:
        end = time.monotonic() + timeout_s
        while not done(out):
            assert time.monotonic() < end, f"not done within {timeout_s} s: " \
                f"{sorted({m['type'] for m in out})}"
            out.extend(await sub.next(0.2))
    return out


def _kinds(messages: list[dict]) -> set[str]:
    return {m["type"] for m in messages}


def _cf_alarm(messages: list[dict]) -> bool:
    return any(m["type"] == "alarm" and m["kind"] == "cf_limit" and m["active"]
               for m in messages)


async def test_the_loop_publishes_records_and_raises_the_cf_alarm(twin):
    hub, recorder, calls = Hub(), FakeRecorder(), []
    loop = LiveLoop(twin.camera, analyzer_factory(twin_trial_config(CONFIG, twin), twin.roadmap),
                    hub,
                    recorder, twin.robot.telemetry, twin.ft_sensor, config=CONFIG,
                    cf_limit_N=1e-4, on_cf=lambda f, over: calls.append((f, over)),
                    frame_unix_s=twin.camera.captured_unix_s, wall_mm=twin.wall_polylines_mm(),
                    # the loop's own work, with the analysis in its thread: the analysis
                    # process is tested on its own (test_analysis_process.py)
                    analysis="thread")
    twin.start()
    loop.start()
    try:
        loop.recording_trial_id = 5
        messages = await _collect_until(hub, lambda out: len(recorder.frames) >= 20 and len(
            recorder.robot) >= 5 and _cf_alarm(out) and {"frame", "ft", "robot", "cf_map",
                                                         "health"} <= _kinds(out))
        loop.recording_trial_id = None
        n_frames = len(recorder.frames)
        # three more frames published after recording stopped
        await _collect_until(hub, lambda out: sum(m["type"] == "frame" for m in out) >= 3)
    finally:
        loop.close()
        twin.close()
    for m in messages:
        json.dumps(m, allow_nan=False)
    frames = [m for m in messages if m["type"] == "frame"]
    ok = [m for m in frames if m["status"] == "ok"]
    assert len(ok) >= 0.8 * len(frames) and ok[-1]["contacts"]
    last = ok[-1]
    assert last["max_f_N"] == pytest.approx(max(c["f_N"] for c in last["contacts"]), abs=1e-6)
    assert last["sum_fx_N"] == pytest.approx(-sum(c["fx_N"] for c in last["contacts"]), abs=1e-5)
    assert last["over_limit"] and last["recording_trial"] == 5
    assert calls and all(over == (f > 1e-4) for f, over in calls)
    # rows: every analysed frame while recording, every F/T sample, the robot's telemetry
    assert all(tid == 5 for tid, _, _ in recorder.frames)
    # nothing after recording stopped but the frame already being analysed then
    assert n_frames <= len(recorder.frames) <= n_frames + 1
    ft_t = np.array([row["t_s"] for tid, row in recorder.resultant if tid == 5])
    assert len(ft_t) >= 10 and np.allclose(np.diff(ft_t), 1 / 60)  # none lost or repeated
    robot_t = np.array([row["t_s"] for tid, row in recorder.robot if tid == 5])
    assert np.all(np.diff(robot_t) > 0)
    assert recorder.frames[-1][2] and set(recorder.frames[-1][2][0]) >= {"contact_id", "f_N"}
    # each frame row keeps the message drawn (the replay's), the images their frame
    drawn = json.loads(recorder.frames[-1][1]["message_json"])
    assert drawn["type"] == "frame" and drawn["frame"] == recorder.frames[-1][1]["frame"]
    assert all(tid == 5 and m["type"] == "image" and m["frame"] == f
               for tid, f, m in recorder.images)
    stats = loop.stats()
    # rates are for `lumenforce bench service`, not for a test on a shared machine
    assert stats["frames"] >= n_frames and stats["camera_fps"] == pytest.approx(30.0)
    assert stats["errors"] == {}, stats["last_error"]


class RecordingHub:
    """A stand-in for the Hub that keeps every message (the Hub keeps only the newest)."""

    clients = 0

    def __init__(self) -> None:
        self.messages: list[dict] = []

    def publish(self, message: dict) -> None:
        self.messages.append(message)

    def of(self, kind: str) -> list[dict]:
        return [m for m in self.messages if m["type"] == kind]


class NoFrames:
    """A camera that never delivers a frame (its wait_frame takes its own, real, time)."""

    fps, size_px = 30.0, (64, 64)

    def __init__(self) -> None:
        self._never = threading.Event()

    def wait_frame(self, timeout_s):
        return self._never.wait(timeout_s)

    def grab(self):
        return None

    def captured_unix_s(self, frame):
        raise AssertionError("no frame was delivered")

    def status(self):
        return DeviceStatus("camera", "simulated", True)


def test_the_device_worker_keeps_its_rates_on_the_loops_clock():
    """On a fake clock the robot telemetry goes out once per 1/robot_rate_hz of that clock,
    the health once per 1/health_rate_hz, and nothing while the clock stands still."""
    hub, clock = RecordingHub(), FakeClock()
    robot = SimulatedRobot()
    loop = LiveLoop(NoFrames(), lambda: pytest.fail("no frame to analyse"), hub, None,
                    robot.telemetry, None, robot_rate_hz=16.0, health_rate_hz=1.0,
                    clock=clock)
    loop.start()
    try:
        clock.wait_for_sleepers(1)  # the device worker ran every task once and waits
        assert (len(hub.of("robot")), len(hub.of("health"))) == (1, 1)
        for step in range(1, 17):  # 16 periods of 1/16 s: one robot message each
            clock.advance(0.0625)
            clock.wait_for_sleepers(1)
            assert len(hub.of("robot")) == 1 + step
        assert len(hub.of("health")) == 2  # the second one at 1 s
        assert loop.stats()["errors"] == {}
    finally:
        loop.close()
    assert not loop.running


def test_a_failing_camera_is_reported_and_retried_every_retry_s_of_the_loops_clock(twin):
    hub, events, clock = RecordingHub(), [], FakeClock()
    camera = FlakyCamera(twin.camera, failures=3)
    loop = LiveLoop(camera, analyzer_factory(twin_trial_config(CONFIG, twin), twin.roadmap),
                    hub, None, twin.robot.telemetry, None, config=CONFIG, retry_s=0.125,
                    on_device_error=lambda name, message: events.append((name, message)),
                    clock=clock)
    twin.start()
    loop.start()
    try:
        # the frame worker waits to retry, the device worker for its next task
        clock.wait_for_sleepers(2)
        assert loop.errors["camera"] == 1
        clock.advance(0.0625)  # half the retry time: no retry
        clock.wait_for_sleepers(2)
        assert loop.errors["camera"] == 1
        clock.advance(0.0625)
        clock.wait_for_sleepers(2)
        assert loop.errors["camera"] == 2
        clock.advance(0.125)
        clock.wait_for_sleepers(2)
        assert loop.errors["camera"] == 3 and events == [events[0]]
        clock.advance(0.125)  # the fourth grab succeeds: frames flow (in the twin's time)
        deadline = time.monotonic() + 120.0
        while loop.frames <= 5:
            assert time.monotonic() < deadline, "no frames within 120 s after recovering"
            time.sleep(0.02)  # polling with a deadline
    finally:
        loop.close()
        twin.close()
    alarms = [m for m in hub.messages if m["type"] == "alarm" and m["kind"] == "device"]
    assert len(alarms) == 2  # one on (the same message for every failure), one off
    assert alarms[0]["active"] and "unplugged" in alarms[0]["message"]
    assert alarms[-1]["active"] is False and alarms[-1]["device"] == "camera"
    assert events[0][0] == "camera" and "unplugged" in events[0][1]
    assert events[-1] == ("camera", None)
    assert loop.frames > 5 and loop.errors["camera"] == 3


def test_throughput_says_whether_the_loop_keeps_up_and_what_limits_it():
    from lumenforce.service.loop import throughput

    assert throughput(None, 30.0, 10.0)["keeping_up"] is None  # too early to tell
    assert throughput(28.0, 30.0, 10.0) == {"analysed_fraction": pytest.approx(28 / 30),
                                            "keeping_up": True, "limited_by": None}
    slow = throughput(8.6, 30.0, 104.0)  # a frame's analysis takes three camera periods
    assert slow["keeping_up"] is False and slow["limited_by"] == "analysis"
    assert slow["analysed_fraction"] == pytest.approx(8.6 / 30)
    # analysis well inside the period, yet behind: the rest of the loop limits it
    assert throughput(15.0, 30.0, 9.0)["limited_by"] == "loop"

"""LiveLoop on the twin: frames, F/T and robot messages, recording, CF alarm, device errors."""

import asyncio
import json
import time

import pytest

from lumenforce.devices.protocols import DeviceError
from lumenforce.service.config import rig_config_from_dict
from lumenforce.service.hub import Hub
from lumenforce.service.loop import LiveLoop, analyzer_factory
from lumenforce.service.twin import DigitalTwin


class FakeRecorder:
    """The Recorder's add methods (H1), keeping the rows."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, dict, list]] = []
        self.resultant: list[tuple[int, dict]] = []
        self.robot: list[tuple[int, dict]] = []

    def add_frame(self, trial_id, frame_row, contacts):
        self.frames.append((trial_id, frame_row, contacts))

    def add_resultant(self, trial_id, row):
        self.resultant.append((trial_id, row))

    def add_robot(self, trial_id, row):
        self.robot.append((trial_id, row))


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

    def status(self):
        return self.camera.status()


@pytest.fixture(scope="module")
def twin():
    config = rig_config_from_dict({"simulation": {"mm_per_px": 0.2}}, environ={})
    t = DigitalTwin(config, insertion_mm=150.0)
    yield t
    t.close()


async def _collect(hub: Hub, seconds: float) -> list[dict]:
    out: list[dict] = []
    async with hub.subscribe() as sub:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            out.extend(await sub.next(0.2))
    return out


async def test_the_loop_publishes_records_and_raises_the_cf_alarm(twin):
    hub, recorder, calls = Hub(), FakeRecorder(), []
    loop = LiveLoop(twin.camera, analyzer_factory(twin.trial_config(), twin.roadmap), hub,
                    recorder, twin.robot.telemetry, twin.ft_sensor, config=twin.config,
                    cf_limit_n=1e-4, on_cf=lambda f, over: calls.append((f, over)),
                    frame_unix_s=twin.camera.captured_unix_s, wall_mm=twin.wall_polylines_mm())
    twin.start()
    loop.start()
    try:
        loop.recording_trial_id = 5
        messages = await _collect(hub, 3.0)
        loop.recording_trial_id = None
        n_frames = len(recorder.frames)
        await asyncio.sleep(0.3)
    finally:
        loop.close()
        twin.close()
    for m in messages:
        json.dumps(m, allow_nan=False)
    kinds = {m["type"] for m in messages}
    assert {"frame", "ft", "robot", "cf_map", "health", "alarm"} <= kinds
    frames = [m for m in messages if m["type"] == "frame"]
    ok = [m for m in frames if m["status"] == "ok"]
    assert len(ok) >= 0.8 * len(frames) and ok[-1]["contacts"]
    last = ok[-1]
    assert last["max_f_N"] == pytest.approx(max(c["f_N"] for c in last["contacts"]), abs=1e-6)
    assert last["sum_fx_N"] == pytest.approx(-sum(c["fx_N"] for c in last["contacts"]), abs=1e-5)
    assert last["over_limit"] and last["recording_trial"] == 5
    assert any(m["type"] == "alarm" and m["kind"] == "cf_limit" and m["active"]
               for m in messages)
    assert calls and all(over == (f > 1e-4) for f, over in calls)
    # rows: every analysed frame while recording, every F/T sample (60 Hz), robot ~20 Hz
    assert n_frames >= 20 and all(tid == 5 for tid, _, _ in recorder.frames)
    # nothing after recording stopped but the frame already being analysed then
    assert n_frames <= len(recorder.frames) <= n_frames + 1
    assert 120 <= len(recorder.resultant) <= 260  # 60 Hz over the ~3 s (longer when loaded)
    assert 20 <= len(recorder.robot) <= 70  # ~20 Hz; fewer when the machine is loaded
    assert recorder.frames[-1][2] and set(recorder.frames[-1][2][0]) >= {"contact_id", "f_N"}
    stats = loop.stats()
    # rates are for `lumenforce bench service`, not for a test on a shared machine
    assert stats["frames"] >= n_frames and stats["camera_fps"] == pytest.approx(30.0)
    assert stats["errors"] == {}


async def test_a_failing_camera_is_reported_and_the_loop_recovers(twin):
    hub, events = Hub(), []
    camera = FlakyCamera(twin.camera, failures=3)
    loop = LiveLoop(camera, analyzer_factory(twin.trial_config(), twin.roadmap), hub,
                    None, twin.robot.telemetry, None, config=twin.config, retry_s=0.1,
                    on_device_error=lambda name, message: events.append((name, message)))
    twin.start()
    loop.start()
    try:
        messages = await _collect(hub, 1.5)
    finally:
        loop.close()
        twin.close()
    alarms = [m for m in messages if m["type"] == "alarm" and m["kind"] == "device"]
    assert alarms[0]["active"] and "unplugged" in alarms[0]["message"]
    assert alarms[-1]["active"] is False and alarms[-1]["device"] == "camera"
    assert events[0][0] == "camera" and "unplugged" in events[0][1]
    assert events[-1] == ("camera", None)
    assert loop.frames > 5 and loop.errors["camera"] == 3

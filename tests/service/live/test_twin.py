"""DigitalTwin: wall-clock stepping, frames and F/T, simulator errors stop the robot."""

import time

import numpy as np
import pytest

from lumenforce.devices.protocols import Camera, ForceSensor, Robot
from lumenforce.service.config import rig_config_from_dict
from lumenforce.service.twin import DigitalTwin
from lumenforce.sim.navigation import SimulationError


@pytest.fixture(scope="module")
def twin():
    config = rig_config_from_dict({"simulation": {"mm_per_px": 0.4}}, environ={})
    t = DigitalTwin(config, insertion_mm=60.0)
    yield t
    t.close()


def test_devices_implement_the_protocols(twin):
    assert isinstance(twin.robot, Robot)
    assert isinstance(twin.camera, Camera)
    assert isinstance(twin.ft_sensor, ForceSensor)
    assert twin.camera.size_px == (540, 960)
    cfg = twin.trial_config()
    assert cfg.calibration.mm_per_px == 0.4
    np.testing.assert_allclose(cfg.base.point_px, twin.base_px())
    assert twin.roadmap().shape == (540, 960)
    assert len(twin.wall_polylines_mm()) >= 2


def test_robot_motion_moves_the_wire_in_real_time(twin):
    twin.start()
    try:
        start = twin.robot.telemetry().insertion_mm
        twin.robot.command_velocity(10.0, 0.0)
        t0 = time.monotonic()
        time.sleep(1.0)
        twin.robot.stop()
        elapsed = time.monotonic() - t0
        moved = twin.robot.telemetry().insertion_mm - start
        # 10 mm/s after a 0.2 s ramp at 50 mm/s^2: 10 * (elapsed - 0.1) mm, within a tick
        assert moved == pytest.approx(10.0 * (elapsed - 0.1), abs=1.0)
        time.sleep(0.5)
        assert twin.sim.state.insertion_mm == pytest.approx(
            twin.robot.telemetry().insertion_mm, abs=0.01)
        assert twin.camera.wait_frame(1.0)
        frame = twin.camera.grab()
        assert frame is not None and frame.image.shape == (540, 960)
        assert abs(twin.camera.captured_unix_s(frame) - time.time()) < 0.5
        samples = twin.ft_sensor.read()
        assert samples and all(np.isfinite(s.as_tuple()).all() for s in samples)
        assert twin.status()["tick_errors"] == 0
    finally:
        twin.close()


def test_a_simulator_error_stops_the_robot_and_refuses_that_direction(twin, monkeypatch):
    limit = twin.sim.state.insertion_mm + 2.0
    real_step = twin.sim.step

    def step(insertion_mm, rotation_deg):
        if insertion_mm > limit:
            raise SimulationError("dead end: the tip is against the closed end (test)")
        return real_step(insertion_mm, rotation_deg)

    monkeypatch.setattr(twin.sim, "step", step)
    twin.start()
    try:
        twin.robot.command_velocity(10.0, 0.0)
        deadline = time.monotonic() + 3.0
        while twin.block() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert twin.block() is not None
        time.sleep(0.1)
        tel = twin.robot.telemetry()
        assert tel.insertion_mm_s == 0.0 and tel.state == "limit"
        assert "dead end" in tel.message
        assert twin.sim.state.insertion_mm <= limit
        assert np.isfinite(twin.wire_mm()).all()
        refused = twin.robot.command_velocity(5.0, 0.0)
        assert refused.insertion_mm_s == 0.0 and "dead end" in (refused.reason or "")
        back = twin.robot.command_velocity(-5.0, 0.0)  # retraction is allowed
        assert back.insertion_mm_s == -5.0
        deadline = time.monotonic() + 3.0
        while twin.block() is not None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert twin.block() is None  # backing off clears it
        twin.robot.stop()
        assert twin.running
    finally:
        twin.close()

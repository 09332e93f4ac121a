"""build_devices and the Runtime on it: simulated, opencv, nidaqmx (missing driver), mixed."""

from __future__ import annotations

import time

import numpy as np
import pytest

from lumenforce.devices.nidaq_ft import NidaqForceSensor, UnavailableForceSensor
from lumenforce.devices.opencv_camera import OpencvCamera
from lumenforce.devices.protocols import DeviceError, DeviceStatus, RobotLimits, RobotTelemetry
from lumenforce.service.config import rig_config_from_dict
from lumenforce.service.rig_devices import build_devices
from lumenforce.service.runtime import Runtime, RuntimeSetupError
from lumenforce.service.twin_rig import make_twin
from tests.devices.test_ati_cal import cal_xml
from tests.devices.test_nidaq_ft import FakeTask
from tests.devices.test_opencv_camera import write_video
from tests.service.api.conftest import rig


def config(tmp_path, **sections):
    return rig_config_from_dict(rig(tmp_path / "data", **sections), environ={})


def twin_of(cfg):
    """The rig's digital twin in this process (the same devices; no worker process to start:
    build_devices only wires them, test_all_simulated_are_the_twins_devices and the Runtime
    tests use the worker process the service runs)."""
    return make_twin(cfg, in_process=True)


def test_all_simulated_are_the_twins_devices(tmp_path) -> None:
    cfg = config(tmp_path)
    twin = make_twin(cfg)
    devices = build_devices(cfg, twin)
    assert devices.camera is twin.camera and devices.robot is twin.robot
    assert devices.ft_sensor is twin.ft_sensor and devices.problems == []
    devices.close()


def test_opencv_and_nidaqmx_with_a_stand_in_task(tmp_path) -> None:
    cal = tmp_path / "FT1.cal"
    cal.write_text(cal_xml())
    video = write_video(tmp_path / "v.avi")
    cfg = config(tmp_path, camera={"driver": "opencv", "source": str(video)},
                 ft_sensor={"driver": "nidaqmx", "device": "Dev2", "calibration_file": str(cal)})
    task = FakeTask()
    devices = build_devices(cfg, twin_of(cfg), ft_task_factory=lambda: task)
    try:
        assert isinstance(devices.camera, OpencvCamera)
        assert isinstance(devices.ft_sensor, NidaqForceSensor)
        assert task.channels[0][0] == "Dev2/ai0:5"
        assert devices.camera.wait_frame(3.0)
    finally:
        devices.close()
    assert task.closed


def test_missing_nidaq_driver_gives_an_unavailable_sensor(tmp_path) -> None:
    cal = tmp_path / "FT1.cal"
    cal.write_text(cal_xml())
    cfg = config(tmp_path, ft_sensor={"driver": "nidaqmx", "calibration_file": str(cal)})
    devices = build_devices(cfg, twin_of(cfg))
    assert isinstance(devices.ft_sensor, UnavailableForceSensor)
    status = devices.ft_sensor.status()
    assert not status.ok and "NI-DAQmx driver is not installed" in status.message
    assert "NI-DAQmx driver is not installed" in devices.problems[0]
    with pytest.raises(DeviceError, match="unavailable"):
        devices.ft_sensor.read()


def test_bad_ft_config_raises_naming_the_key(tmp_path) -> None:
    cfg = config(tmp_path, ft_sensor={"driver": "nidaqmx"})
    with pytest.raises(DeviceError, match="ft_sensor.calibration_file"):
        build_devices(cfg, twin_of(cfg))
    bad = tmp_path / "bad.cal"
    bad.write_text("<FTSensor>")
    cfg = config(tmp_path, ft_sensor={"driver": "nidaqmx", "calibration_file": str(bad)})
    with pytest.raises(DeviceError, match="bad.cal: not well-formed"):
        build_devices(cfg, twin_of(cfg))


class ExternalRobot:
    """A stand-in real robot for the mixed rig."""

    def __init__(self) -> None:
        self.closed = False
        self.insertion_mm = 12.0

    @property
    def limits(self) -> RobotLimits:
        return RobotLimits()

    def command_velocity(self, insertion_mm_s: float, rotation_deg_s: float):  # pragma: no cover
        raise AssertionError

    def stop(self) -> None:
        pass

    def emergency_stop(self, message: str = "emergency stop") -> None:
        pass

    def reset(self) -> None:
        pass

    def telemetry(self) -> RobotTelemetry:
        return RobotTelemetry(time.monotonic(), self.insertion_mm, 30.0, 0.0, 0.0, "idle")

    def status(self) -> DeviceStatus:
        return DeviceStatus("robot", "real", True)

    def close(self) -> None:
        self.closed = True


def test_mixed_rig_twin_follows_the_real_robot(tmp_path, monkeypatch) -> None:
    from lumenforce.devices import dynamixel_robot

    robot = ExternalRobot()
    monkeypatch.setattr(dynamixel_robot.DynamixelRobot, "from_config",
                        classmethod(lambda cls, section: robot))
    cfg = config(tmp_path, robot={"driver": "dynamixel"})
    twin = twin_of(cfg)
    followed = []
    monkeypatch.setattr(twin, "follow", followed.append)
    devices = build_devices(cfg, twin)
    assert devices.robot is robot and devices.camera is twin.camera
    assert followed == [robot]
    devices.close()
    assert followed == [robot, None] and robot.closed


def test_unconnectable_robot_refuses_start(tmp_path) -> None:
    cfg = config(tmp_path, robot={"driver": "dynamixel", "port": str(tmp_path / "ttyNONE")})
    with pytest.raises(DeviceError, match="ttyNONE"):
        build_devices(cfg, twin_of(cfg))


def test_runtime_runs_with_the_ft_sensor_unavailable(tmp_path) -> None:
    cal = tmp_path / "FT1.cal"
    cal.write_text(cal_xml())
    cfg = config(tmp_path, ft_sensor={"driver": "nidaqmx", "calibration_file": str(cal)})
    runtime = Runtime(cfg)
    runtime.start()
    try:
        deadline = time.monotonic() + 10
        health = runtime.health()
        while time.monotonic() < deadline and not any(
                a["active"] and "ft_sensor" in str(a) for a in health["alarms"]):
            time.sleep(0.1)  # polling with a deadline
            health = runtime.health()
        ft = [d for d in health["devices"] if d["name"] == "ft_sensor"][0]
        assert not ft["ok"] and "NI-DAQmx driver is not installed" in ft["message"]
        assert health["status"] == "degraded" and health["loop"].get("running", True)
        assert any(a["active"] and "ft_sensor" in str(a) for a in health["alarms"])
        assert np.isfinite(runtime.robot.telemetry().insertion_mm)
    finally:
        runtime.close()


def test_runtime_refuses_an_unconnectable_robot_clearly(tmp_path) -> None:
    cfg = config(tmp_path, robot={"driver": "dynamixel", "port": str(tmp_path / "ttyNONE")})
    runtime = Runtime(cfg)
    with pytest.raises(RuntimeSetupError, match="ttyNONE"):
        runtime.start()

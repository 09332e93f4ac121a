"""The service's device factory: (camera, robot, ft_sensor) of a RigConfig by driver name.

"simulated" -> the DigitalTwin's device; camera "opencv" -> OpencvCamera; robot "dynamixel" ->
DynamixelRobot (imported lazily); ft_sensor "nidaqmx" -> NidaqForceSensor with the ATI .cal.
Mixed rigs: a real robot with the twin's camera or F/T makes the twin follow the robot's
measured insertion and rotation. Failures: a bad config (no or malformed .cal file) or a robot
that cannot be connected raise DeviceError (nothing moves); an F/T sensor whose DAQ cannot be
opened (e.g. the NI-DAQmx driver missing) becomes an UnavailableForceSensor (status not ok with
the reason, read() raises) and is listed in `problems`, so the service runs and shows it; an
OpenCV camera that cannot deliver reports it in status() and keeps reconnecting.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from lumenforce.devices.protocols import Camera, DeviceError, DeviceValueError, ForceSensor, Robot

if TYPE_CHECKING:
    from lumenforce.service.config import RigConfig
    from lumenforce.sim.twin import DigitalTwin


@dataclass
class RigDevices:
    """The rig's devices; problems: devices that could not be opened (and why); close() shuts
    down what the factory opened (not the twin)."""

    camera: Camera
    robot: Robot
    ft_sensor: ForceSensor
    problems: list[str] = field(default_factory=list)
    closers: list[Callable[[], None]] = field(default_factory=list)

    def close(self) -> None:
        """Close the opened devices in reverse order (errors are swallowed: shutting down)."""
        closers, self.closers = self.closers, []
        for closer in reversed(closers):
            try:
                closer()
            except Exception:  # noqa: BLE001 - close everything we can
                pass


def _twin(twin: DigitalTwin | None, what: str) -> DigitalTwin:
    if twin is None:
        raise DeviceError(f"{what}.driver = 'simulated' needs the digital twin")
    return twin


def build_camera(config: RigConfig, twin: DigitalTwin | None) -> tuple[Camera, Any]:
    """The camera and its closer (None for the twin's)."""
    cam = config.camera
    if cam.driver == "simulated":
        return _twin(twin, "camera").camera, None
    if cam.driver == "opencv":
        from lumenforce.devices.opencv_camera import OpencvCamera

        camera = OpencvCamera(cam.source, cam.fps, cam.width, cam.height)
        camera.start()
        return camera, camera.close
    raise DeviceValueError("camera.driver", f"unknown driver {cam.driver!r}")


def build_robot(config: RigConfig, twin: DigitalTwin | None) -> tuple[Robot, Any]:
    """The robot and its closer (None for the twin's); DeviceError when it cannot connect."""
    section = config.robot
    if section.driver == "simulated":
        return _twin(twin, "robot").robot, None
    if section.driver == "dynamixel":
        try:
            from lumenforce.devices import dynamixel_robot
        except ImportError as exc:
            raise DeviceError(f"robot.driver = 'dynamixel': the driver cannot be loaded ({exc})"
                              ) from None
        robot = dynamixel_robot.DynamixelRobot.from_config(section)
        return robot, robot.close
    raise DeviceValueError("robot.driver", f"unknown driver {section.driver!r}")


def build_ft_sensor(config: RigConfig, twin: DigitalTwin | None,
                    task_factory: Any = None) -> tuple[ForceSensor, Any, str | None]:
    """The F/T sensor, its closer and the problem (None when it opened). A missing or
    malformed calibration file raises (bad config); a DAQ that cannot be opened gives an
    UnavailableForceSensor and the reason."""
    section = config.ft_sensor
    if section.driver == "simulated":
        return _twin(twin, "ft_sensor").ft_sensor, None, None
    if section.driver == "nidaqmx":
        from lumenforce.devices.ati_cal import load_cal
        from lumenforce.devices.nidaq_ft import NidaqForceSensor, UnavailableForceSensor

        if section.calibration_file is None:
            raise DeviceValueError("ft_sensor.calibration_file",
                                   "the sensor's ATI .cal file is required for driver 'nidaqmx'")
        calibration = load_cal(section.calibration_file, section.calibration_index)
        sensor = NidaqForceSensor(section.device, calibration, section.rate_hz,
                                  task_factory=task_factory)
        try:
            sensor.start()
        except DeviceError as exc:
            unavailable = UnavailableForceSensor(str(exc), section.rate_hz)
            return unavailable, None, str(exc)
        return sensor, sensor.close, None
    raise DeviceValueError("ft_sensor.driver", f"unknown driver {section.driver!r}")


def build_devices(config: RigConfig, twin: DigitalTwin | None = None, *,
                  ft_task_factory: Any = None) -> RigDevices:
    """All three devices of `config` (see the module docstring); on an error everything
    opened so far is closed again."""
    closers: list[Callable[[], None]] = []
    problems: list[str] = []
    try:
        robot, close_robot = build_robot(config, twin)
        if close_robot is not None:
            closers.append(close_robot)
        camera, close_camera = build_camera(config, twin)
        if close_camera is not None:
            closers.append(close_camera)
        ft, close_ft, problem = build_ft_sensor(config, twin, ft_task_factory)
        if close_ft is not None:
            closers.append(close_ft)
        if problem is not None:
            problems.append(problem)
    except BaseException:
        RigDevices.close(RigDevices(None, None, None, closers=closers))  # type: ignore[arg-type]
        raise
    devices = RigDevices(camera, robot, ft, problems, closers)
    if twin is not None and config.robot.driver != "simulated":
        twin.follow(robot)
        closers.append(lambda: twin.follow(None))  # runs first on close
    return devices

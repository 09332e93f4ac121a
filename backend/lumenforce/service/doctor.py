"""`lumenforce doctor`: check each configured device, print what was found and what to fix.

run_doctor(config, echo) -> 0 when every configured device answered, 1 otherwise. Nothing moves:
the robot is only probed (D1's `dynamixel_robot.probe`: models, firmware, error status), the DAQ
is only listed, the camera is opened and read for a few frames.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from lumenforce.errors import LumenForceError

if TYPE_CHECKING:
    from lumenforce.service.config import RigConfig

Echo = Callable[[str], None]


def _check_robot(config: RigConfig, echo: Echo) -> bool:
    section = config.robot
    if section.driver == "simulated":
        echo("robot: simulated (digital twin) - nothing to check")
        return True
    echo(f"robot: dynamixel on {section.port} at {section.baudrate} baud, "
         f"insertion id {section.insertion_id}, rotation id {section.rotation_id}")
    if not section.port.startswith(("COM", "\\\\")) and not os.path.exists(section.port):
        echo(f"  FAIL: {section.port} does not exist")
        echo("  fix: plug in the U2D2 and set [robot] port (ls /dev/ttyUSB* /dev/serial/by-id/)")
        return False
    try:
        from lumenforce.devices.dynamixel_robot import probe
    except ImportError as exc:
        echo(f"  FAIL: the dynamixel driver cannot be loaded: {exc}")
        echo("  fix: pip install dynamixel-sdk")
        return False
    try:
        report = probe(section)
    except (LumenForceError, OSError) as exc:
        report = {"ok": False, "servos": {}, "problems": [str(exc)]}
    for role, info in dict(report.get("servos", {})).items():
        if "error" in info:
            echo(f"  {role}: id {info.get('id')}: {info['error']}")
        else:
            details = ", ".join(f"{k} {v}" for k, v in info.items())
            echo(f"  {role}: {details}")
    problems = list(report.get("problems", []))
    for problem in problems:
        echo(f"  FAIL: {problem}")
    if problems or not report.get("ok", False):
        echo("  fix: check power to the servos, the cable, [robot] baudrate and the IDs "
             "(Dynamixel Wizard can scan the bus), on Linux group dialout; a servo with a "
             "hardware error needs its cause removed and a reboot")
        return False
    return True


def _check_ft(config: RigConfig, echo: Echo) -> bool:
    section = config.ft_sensor
    if section.driver == "simulated":
        echo("ft_sensor: simulated (digital twin) - nothing to check")
        return True
    from lumenforce.devices.ati_cal import load_cal
    from lumenforce.devices.nidaq_ft import driver_info

    echo(f"ft_sensor: nidaqmx device {section.device!r} (ai0:5 differential) at "
         f"{section.rate_hz:g} Hz")
    ok = True
    if section.calibration_file is None:
        echo("  FAIL: no calibration file")
        echo("  fix: set [ft_sensor] calibration_file to the sensor's ATI .cal (on its CD)")
        ok = False
    else:
        try:
            cal = load_cal(Path(section.calibration_file), section.calibration_index)
        except LumenForceError as exc:
            echo(f"  FAIL: calibration: {exc}")
            echo("  fix: use the sensor's original .cal file from ATI")
            ok = False
        else:
            echo(f"  calibration: {cal.serial} {cal.body_style} {cal.part_number}, "
                 f"CalFileVersion {cal.cal_file_version}, matrix from {cal.matrix_source}, "
                 f"max Fx/Fy/Fz {cal.max_ft[0]:g}/{cal.max_ft[1]:g}/{cal.max_ft[2]:g} N, "
                 f"Tx/Ty/Tz {cal.max_ft[3]:g}/{cal.max_ft[4]:g}/{cal.max_ft[5]:g} N*mm")
    version, devices, error = driver_info()
    if error is not None:
        echo(f"  FAIL: {error}")
        return False
    echo(f"  NI-DAQmx driver {version}; devices: {', '.join(devices) or 'none'}")
    if not any(d.split(" ")[0] == section.device for d in devices):
        echo(f"  FAIL: device {section.device!r} not found")
        echo("  fix: set [ft_sensor] device to one of the names above (NI MAX / "
             "nidaqmx System.devices), check the USB/PCIe connection")
        return False
    return ok


def _check_camera(config: RigConfig, echo: Echo, frames: int = 10) -> bool:
    cam = config.camera
    if cam.driver == "simulated":
        echo("camera: simulated (digital twin) - nothing to check")
        return True
    import cv2

    from lumenforce.devices.opencv_camera import parse_source

    source = parse_source(cam.source)
    requested = f"{cam.width or '?'}x{cam.height or '?'} px" if cam.width or cam.height else ""
    echo(f"camera: opencv source {source!r}, {cam.fps:g} fps {requested}".rstrip())
    cap = cv2.VideoCapture(source)
    try:
        if not cap.isOpened():
            echo(f"  FAIL: cannot open {source!r}")
            echo("  fix: check [camera] source (a device index like 0, an existing video file "
                 "or a reachable stream URL); on Linux: ls /dev/video*, group video")
            return False
        if isinstance(source, int):
            if cam.width:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(cam.width))
            if cam.height:
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(cam.height))
            cap.set(cv2.CAP_PROP_FPS, cam.fps)
        t0 = time.monotonic()
        shape = None
        got = 0
        for _ in range(frames):
            ok, image = cap.read()
            if not ok or image is None:
                break
            shape = image.shape
            got += 1
        elapsed = time.monotonic() - t0
        if shape is None:
            echo("  FAIL: opened but delivered no frame")
            echo("  fix: another program may hold the camera, or the stream/file is empty")
            return False
        reported = cap.get(cv2.CAP_PROP_FPS)
        measured = f", measured {got / elapsed:.1f} fps" if elapsed > 0 and got > 1 else ""
        echo(f"  found {shape[1]}x{shape[0]} px, reported {reported:g} fps{measured}")
        ok_all = True
        if (cam.width and cam.width != shape[1]) or (cam.height and cam.height != shape[0]):
            echo(f"  WARN: requested {cam.width}x{cam.height}, the source delivers "
                 f"{shape[1]}x{shape[0]}")
        if reported and reported > 0 and abs(reported - cam.fps) > 0.5:
            echo(f"  WARN: [camera] fps = {cam.fps:g} but the source reports {reported:g}")
        return ok_all
    finally:
        cap.release()


def run_doctor(config: RigConfig, echo: Echo = print) -> int:
    """Check robot, F/T sensor and camera of `config`; 0 when all are usable, else 1."""
    results = []
    for check in (_check_robot, _check_ft, _check_camera):
        try:
            results.append(check(config, echo))
        except Exception as exc:  # noqa: BLE001 - a doctor reports, it does not crash
            echo(f"  FAIL: unexpected {type(exc).__name__}: {exc}")
            results.append(False)
    failed = results.count(False)
    echo("doctor: all devices ok" if not failed else f"doctor: {failed} device(s) need attention")
    return 0 if not failed else 1

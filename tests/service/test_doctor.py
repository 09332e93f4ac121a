"""run_doctor: what it prints and returns for each kind of device."""

from __future__ import annotations

from lumenforce.devices.dxl_emulator import DxlEmulator
from lumenforce.service.config import rig_config_from_dict
from lumenforce.service.doctor import run_doctor
from tests.devices.test_ati_cal import cal_xml
from tests.devices.test_opencv_camera import write_video


def doctor(tmp_path, **sections) -> tuple[int, str]:
    data = {"server": {"data_dir": str(tmp_path / "data")}, **sections}
    lines: list[str] = []
    code = run_doctor(rig_config_from_dict(data, environ={}), lines.append)
    return code, "\n".join(lines)


def test_all_simulated_is_ok(tmp_path) -> None:
    code, out = doctor(tmp_path)
    assert code == 0 and "all devices ok" in out and out.count("simulated") == 3


def test_camera_file_resolution_and_rate(tmp_path) -> None:
    video = write_video(tmp_path / "v.avi")
    code, out = doctor(tmp_path, camera={"driver": "opencv", "source": str(video), "fps": 25})
    assert code == 0, out
    assert "found 64x48 px, reported 25 fps" in out


def test_missing_camera_and_missing_daq_driver_say_what_to_fix(tmp_path) -> None:
    cal = tmp_path / "FT1.cal"
    cal.write_text(cal_xml())
    code, out = doctor(tmp_path, camera={"driver": "opencv", "source": str(tmp_path / "x.avi")},
                       ft_sensor={"driver": "nidaqmx", "calibration_file": str(cal)})
    assert code == 1
    assert "cannot open" in out and "fix: check [camera] source" in out
    assert "calibration: FT1 Mini40 SI-20-1" in out and "Axis+BasicTransform" in out
    assert "NI-DAQmx driver is not installed" in out and "ni-daqmx" in out
    assert "2 device(s) need attention" in out


def test_malformed_cal_is_named(tmp_path) -> None:
    bad = tmp_path / "bad.cal"
    bad.write_text(cal_xml().replace('ForceUnits="N"', 'ForceUnits="x"'))
    code, out = doctor(tmp_path, ft_sensor={"driver": "nidaqmx", "calibration_file": str(bad)})
    assert code == 1 and "ForceUnits: unknown unit 'x'" in out


def test_robot_on_the_emulator_models_and_firmware(tmp_path) -> None:
    with DxlEmulator() as emu:
        code, out = doctor(tmp_path, robot={"driver": "dynamixel", "port": emu.port})
    assert "insertion: id 1, model 1010" in out and "firmware" in out, out
    assert "rotation: id 2, model 1010" in out
    assert code == 0, out


def test_robot_port_missing_and_wrong_id(tmp_path) -> None:
    code, out = doctor(tmp_path, robot={"driver": "dynamixel", "port": str(tmp_path / "nope")})
    assert code == 1 and "does not exist" in out and "fix: plug in the U2D2" in out
    with DxlEmulator() as emu:
        code, out = doctor(tmp_path, robot={"driver": "dynamixel", "port": emu.port,
                                            "rotation_id": 7})
    assert code == 1 and "id 7" in out and "fix:" in out

"""DynamixelRobot end to end against the emulator, plus dxl_units against hand values."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator

import dynamixel_sdk.port_handler as sdk_port
import pytest

from lumenforce.devices import dxl_units as u
from lumenforce.devices.dxl_emulator import DxlEmulator
from lumenforce.devices.dynamixel_robot import DynamixelRobot, DynamixelSettings, probe
from lumenforce.devices.protocols import (
    DeviceError,
    DeviceStateError,
    DeviceValueError,
    Robot,
    RobotLimits,
)


@pytest.fixture(autouse=True)
def _short_latency(monkeypatch: pytest.MonkeyPatch) -> None:
    # a reply may take ~100 ms: the emulator is a thread of this process on a loaded machine
    monkeypatch.setattr(sdk_port, "LATENCY_TIMER", 50)


def wait_for(cond: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)  # polling with a deadline
    return cond()


def test_units_against_hand_values() -> None:
    # 10 mm wheel: 1 raw = 0.229 rpm = 0.0038167 rev/s * 31.416 mm = 0.119904 mm/s
    assert u.raw_to_insertion_mm_s(1, 10.0) == pytest.approx(0.119904, rel=1e-5)
    assert u.insertion_mm_s_to_raw(20.0, 10.0) == pytest.approx(166.80, rel=1e-4)
    # gantry 2: 1 raw = 0.229 rpm * 6 = 1.374 deg/s of the servo, 0.687 deg/s of the drive
    assert u.raw_to_rotation_deg_s(1, 2.0) == pytest.approx(0.687)
    assert u.rotation_deg_s_to_raw(180.0, 1.0) == pytest.approx(131.004, rel=1e-5)
    assert u.ticks_to_insertion_mm(4096, 10.0) == pytest.approx(math.pi * 10)
    assert u.ticks_to_rotation_deg(1024, 2.0) == pytest.approx(45.0)
    assert u.to_signed(0xFFFFFF9C, 32) == -100 and u.to_signed(0xFFD8, 16) == -40
    assert u.to_le_bytes(-100) == [0x9C, 0xFF, 0xFF, 0xFF]
    assert u.round_raw(-2.5) == -3 and u.round_raw(2.5) == 3
    odo = u.Odometer()
    for raw in (0x7FFFFFF0, 0x80000010 - (1 << 32)):
        odo.update(raw)
    assert odo.ticks == 0x20
    odo.rebase()
    odo.update(5)
    odo.update(15)
    assert odo.ticks == 0x20 + 10


@pytest.fixture()
def emu() -> Iterator[DxlEmulator]:
    e = DxlEmulator(((1, 1010), (2, 1010)))
    yield e
    e.close()


def make(emu: DxlEmulator, **kw: object) -> DynamixelRobot:
    settings = DynamixelSettings(port=emu.port, insertion_id=1, rotation_id=2,
                                 wheel_diameter_mm=10.0, gantry_ratio=1.0, max_retries=2,
                                 **kw)  # type: ignore[arg-type]
    return DynamixelRobot(settings, RobotLimits())


@pytest.fixture()
def robot(emu: DxlEmulator) -> Iterator[DynamixelRobot]:
    r = make(emu)
    r.connect()
    yield r
    r.close()


def test_connect_sequence(emu: DxlEmulator, robot: DynamixelRobot) -> None:
    assert isinstance(robot, Robot)
    for i in (1, 2):
        s = emu.servo(i)
        assert s.table[11] == 1 and s.torque_on and s.watchdog == 5
    assert robot.info[1]["model"] == 1010 and robot.info[1]["firmware"] == 46
    assert wait_for(lambda: robot.cycles > 10)
    assert robot.status().ok and robot.status().kind == "real"


def test_wrong_model_wrong_id_wrong_port(emu: DxlEmulator) -> None:
    with DxlEmulator(((1, 1060), (2, 1010))) as other:
        with pytest.raises(DeviceError, match=r"id 1 .*model number 1060"):
            make(other).connect()
        assert not other.servos[1].torque_on and not other.servos[2].torque_on
    r = DynamixelRobot(DynamixelSettings(port=emu.port, insertion_id=1, rotation_id=9))
    with pytest.raises(DeviceError, match=r"rotation servo id 9 does not answer"):
        r.connect()
    assert not emu.servo(1).torque_on and emu.servo(1).goal_velocity_raw == 0
    with pytest.raises(DeviceError, match=r"/nonexistent/ttyUSB9"):
        DynamixelRobot(DynamixelSettings(port="/nonexistent/ttyUSB9")).connect()


def test_config_above_servo_velocity_limit_refused(emu: DxlEmulator) -> None:
    r = DynamixelRobot(DynamixelSettings(port=emu.port), RobotLimits(max_insertion_mm_s=40.0))
    with pytest.raises(DeviceValueError, match=r"max_insertion_mm_s.*Velocity Limit 210"):
        r.connect()
    assert not emu.servo(1).torque_on and emu.goal_writes == []


def test_jog_reaches_goal_registers_and_positions_integrate(
        emu: DxlEmulator, robot: DynamixelRobot) -> None:
    cmd = robot.command_velocity(6.0, -90.0)
    assert cmd.reason is None
    # 6 mm/s on 10 mm: 50.04 raw -> 50; -90 deg/s: -65.5 raw -> -66
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw == 50
                    and emu.servo(2).goal_velocity_raw == -66)
    t0 = robot.telemetry()
    assert wait_for(lambda: robot.telemetry().t_s - t0.t_s >= 0.5, 10.0)  # bus time
    t1 = robot.telemetry()
    assert t1.state == "moving"
    assert t1.insertion_mm_s == pytest.approx(50 * 0.119904, rel=1e-4)
    dt = t1.t_s - t0.t_s
    # positions and t_s come from different bus reads: allow a few 60 Hz bus periods
    assert t1.insertion_mm - t0.insertion_mm == pytest.approx(50 * 0.119904 * dt, abs=0.3)
    assert t1.rotation_deg - t0.rotation_deg == pytest.approx(-66 * 1.374 * dt, abs=6.0)
    clamped = robot.command_velocity(100.0, 0.0)
    assert clamped.insertion_mm_s == 20.0 and "20 mm/s" in (clamped.reason or "")
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw == 166)
    robot.stop()
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw == 0)


def test_alert_faults_and_only_reboot_recovers(emu: DxlEmulator,
                                               robot: DynamixelRobot) -> None:
    robot.command_velocity(5.0, 0.0)
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw != 0)
    assert wait_for(lambda: robot.telemetry().insertion_mm_s > 0.0)
    before = robot.telemetry().insertion_mm
    emu.raise_alert(1, 0x04)
    assert wait_for(lambda: robot.telemetry().state == "fault")
    assert "overheating" in robot.status().message and not robot.status().ok
    with pytest.raises(DeviceStateError):
        robot.command_velocity(1.0, 0.0)
    with pytest.raises(DeviceStateError):
        robot.reset()
    robot.reboot()
    assert emu.servo(1).reboots == 1 and emu.servo(1).torque_on
    assert robot.status().ok
    after = robot.telemetry().insertion_mm
    assert after == pytest.approx(before, abs=1.0)   # odometry survived the one-turn reset
    robot.command_velocity(2.0, 0.0)
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw > 0)


def test_silence_retries_then_fault_and_stop(emu: DxlEmulator,
                                             robot: DynamixelRobot) -> None:
    robot.command_velocity(5.0, 10.0)
    assert wait_for(lambda: emu.servo(2).goal_velocity_raw != 0)
    emu.silence([2])
    assert wait_for(lambda: robot.telemetry().state == "fault")
    assert "no answer" in robot.status().message
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw == 0)
    emu.silence([2], on=False)
    robot.reset()
    assert robot.status().ok


def test_corrupt_crc_is_a_comm_error(emu: DxlEmulator, robot: DynamixelRobot) -> None:
    emu.corrupt_crc([1])
    assert wait_for(lambda: robot.telemetry().state == "fault")


def test_unplugged_adapter_is_recovered(emu: DxlEmulator, robot: DynamixelRobot) -> None:
    robot.command_velocity(5.0, 0.0)
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw != 0)
    emu.disconnect()
    assert wait_for(lambda: robot.telemetry().state == "fault")
    assert "lost" in robot.status().message
    emu.reconnect()
    assert wait_for(lambda: robot.status().ok, 5.0)
    s = emu.servo(1)
    assert s.torque_on and s.watchdog == 5 and s.goal_velocity_raw == 0
    robot.command_velocity(3.0, 0.0)
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw == 25)


def test_watchdog_stops_a_dead_host(emu: DxlEmulator) -> None:
    r = make(emu)
    r.connect()
    r.command_velocity(5.0, 0.0)
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw != 0)
    r._run.clear()          # the host "dies": no more bus cycles  # noqa: SLF001
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw == 0, 1.0)
    assert emu.servo(1).watchdog == -1
    r.close()


def test_close_torque_off(emu: DxlEmulator) -> None:
    r = make(emu)
    r.connect()
    r.command_velocity(5.0, 0.0)
    assert wait_for(lambda: emu.servo(1).goal_velocity_raw != 0)
    r.close()
    assert not emu.servo(1).torque_on and emu.servo(1).goal_velocity_raw == 0


def test_probe(emu: DxlEmulator) -> None:
    class Section:
        port, baudrate, insertion_id, rotation_id = emu.port, 57600, 1, 2
    emu.raise_alert(2, 0x20)
    out = probe(Section())
    assert out["servos"]["insertion"]["model_name"] == "XH430-W210"
    assert out["servos"]["insertion"]["velocity_limit_raw"] == 210
    assert out["servos"]["rotation"]["hardware_error_status"] == 0x20
    assert not out["ok"] and "overload" in out["problems"][0]
    assert not emu.servo(1).torque_on


def test_factory_default_servos_work_with_the_documented_keys_alone() -> None:
    """A W210 for insertion and a W350 for rotation at their factory Velocity Limits (210 and
    130 raw): the unset speed limits are lowered to what the servos allow (the default
    180 deg/s needs 30.0 rpm, the W350 allows 29.8), while a configured value above a limit is
    still refused before anything moves."""
    from lumenforce.service.config import RobotSection

    with DxlEmulator(((1, 1010), (2, 1000))) as e:
        e.servo(2).set_velocity_limit(130)
        section = RobotSection(driver="dynamixel", port=e.port, insertion_id=1, rotation_id=2,
                               wheel_diameter_mm=10.0)
        robot = DynamixelRobot.from_config(section)
        try:
            lim = robot.limits
            assert lim.max_insertion_mm_s == 20.0  # the default is within the W210's 48 rpm
            assert lim.max_rotation_deg_s == pytest.approx(130 * u.VELOCITY_UNIT_RPM * 6.0,
                                                           rel=1e-6)
            assert lim.max_rotation_deg_s < 180.0
            assert e.servo(2).torque_on
        finally:
            robot.close()
        explicit = section.model_copy(update={"max_rotation_deg_s": 180.0})
        with pytest.raises(DeviceValueError, match=r"max_rotation_deg_s: 180 needs 30.0 rpm.*"
                                                   r"Velocity Limit 130"):
            DynamixelRobot.from_config(explicit)
        assert not e.servo(2).torque_on


def test_one_limit_policy_for_the_real_and_the_simulated_robot(robot: DynamixelRobot) -> None:
    """The same request at the same place gets the same answer from both robots: a speed
    beyond the limit clamped, motion further into a travel bound refused, the same words."""
    from lumenforce.devices.sim_robot import SimulatedRobot

    twin = SimulatedRobot(robot.limits)  # both at insertion 0 mm, the travel minimum
    for request in ((-5.0, 0.0), (1e3, -1e4), (3.0, 90.0)):
        real, simulated = robot.command_velocity(*request), twin.command_velocity(*request)
        assert real.reason == simulated.reason
        assert real.insertion_mm_s == simulated.insertion_mm_s
        assert real.rotation_deg_s == simulated.rotation_deg_s
    robot.stop()

"""The twin's devices without the twin: a blocked direction is refused and reported, frames are
copies of the delivered buffer at their exposure times, a down twin is reported and raises."""

import numpy as np
import pytest

from lumenforce.devices.protocols import DeviceStateError, RobotLimits
from lumenforce.devices.sim_ft import SimulatedForceSensor
from lumenforce.devices.sim_robot import SimulatedRobot
from lumenforce.devices.twin_devices import (
    Block,
    TwinCamera,
    TwinForceSensor,
    TwinRobot,
    TwinWorkerError,
)


def test_a_blocked_direction_is_refused_and_the_other_allowed():
    robot = TwinRobot(SimulatedRobot(RobotLimits(), insertion_mm=30.0))
    robot.set_block(Block(30.0, 0.0, +1, 0, "dead end (test)", 0.0))
    refused = robot.command_velocity(5.0, 30.0)
    assert refused.insertion_mm_s == 0.0 and refused.rotation_deg_s == 30.0
    assert "insertion refused: dead end (test)" in refused.reason
    assert robot.command_velocity(-5.0, 0.0).insertion_mm_s == -5.0
    tel = robot.advance_to(1.0)
    assert tel.insertion_mm == pytest.approx(30.0 - 5.0 * (1.0 - 0.05))  # after a 0.1 s ramp
    assert robot.telemetry().message.startswith("dead end (test)")
    assert robot.status().ok and robot.status().message == "dead end (test)"
    robot.set_block(None)
    assert robot.command_velocity(5.0, 0.0).insertion_mm_s == 5.0


def test_a_stall_stops_both_axes_without_latching_but_a_fault_latches():
    robot = TwinRobot(SimulatedRobot(RobotLimits()))
    robot.command_velocity(5.0, 30.0)
    robot.advance_to(0.5)
    robot.stall("stalled (test)")
    assert robot.telemetry().state != "fault"
    assert robot.command_velocity(5.0, 0.0).insertion_mm_s == 5.0  # no reset needed
    robot.fault("twin failed (test)")
    tel = robot.telemetry()
    assert tel.state == "fault" and "twin failed (test)" in tel.message
    with pytest.raises(DeviceStateError, match="reset"):
        robot.command_velocity(5.0, 0.0)
    robot.reset()
    assert robot.command_velocity(5.0, 0.0).insertion_mm_s == 5.0


def test_frames_are_copies_of_the_delivered_buffer():
    down: list[str | None] = [None]
    camera = TwinCamera(10.0, (4, 6), lambda: down[0], start_unix_s=100.0)
    buffers = [np.full((4, 6), 10, np.uint8), np.full((4, 6), 20, np.uint8)]
    camera.attach(buffers[0])
    assert camera.grab() is None and not camera.wait_frame(0.0)
    camera.deliver(buffers[1], 0.1, available_unix_s=100.13)
    assert camera.wait_frame(0.0)
    frame = camera.grab()
    assert frame.index == 0 and frame.t_s == pytest.approx(0.1)
    assert (frame.image == 20).all() and not frame.image.flags.writeable
    buffers[1][:] = 99  # the twin draws the next frame: the handed-out copy is untouched
    assert (frame.image == 20).all()
    assert camera.captured_unix_s(frame) == pytest.approx(100.13)
    camera.deliver(buffers[0], 0.35, available_unix_s=100.4)  # frames 1 and 2 due: newest wins
    frame = camera.grab()
    assert frame.index == 2 and camera.dropped_frames == 1
    down[0] = "the worker died (test)"
    assert not camera.status().ok and camera.status().message == "the worker died (test)"
    camera.deliver(buffers[1], 0.5, available_unix_s=100.5)
    with pytest.raises(TwinWorkerError, match="died"):
        camera.grab()
    down[0] = None
    camera.attach(None)
    with pytest.raises(DeviceStateError, match="closed"):
        camera.grab()


def test_the_sensor_samples_the_resultant_and_reports_a_down_twin():
    down: list[str | None] = [None]
    load_N = [0.0]
    sensor = TwinForceSensor(SimulatedForceSensor(
        lambda t: (load_N[0], 0.0, 0.0, 0.0, 0.0, 0.0), rate_hz=50.0, seed=1), lambda: down[0])
    sensor.advance_to(0.2)
    unloaded = sensor.read()
    load_N[0] = 0.1
    sensor.advance_to(0.4)
    loaded = sensor.read()
    assert len(unloaded) == len(loaded) == 10 and sensor.rate_hz == 50.0
    # the sensor's bias and noise aside, it measures the load it is given
    step = np.mean([s.fx_N for s in loaded]) - np.mean([s.fx_N for s in unloaded])
    assert step == pytest.approx(0.1, abs=0.02)
    down[0] = "restarting (test)"
    assert not sensor.status().ok

"""NidaqForceSensor: conversion through a stand-in Task, and the real missing-driver path."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from lumenforce.devices import ForceSensor
from lumenforce.devices.ati_cal import parse_cal
from lumenforce.devices.nidaq_ft import NidaqDriverMissing, NidaqForceSensor, driver_info
from lumenforce.devices.protocols import DeviceStateError
from tests.devices.test_ati_cal import cal_xml, expected_matrix

CAL = parse_cal(cal_xml())
M = expected_matrix(np.array([0.0, 0.0, 0.005]))


class FakeTask:
    """Stands in for nidaqmx.Task: records the configuration, returns scripted volts."""

    def __init__(self) -> None:
        self.channels: list[tuple[str, dict]] = []
        self.timing_args: tuple = ()
        self.started = self.closed = False
        self.volts = np.zeros(6)
        self.spike: int | None = None  # gauge that hits 10 V in one sample
        self.reads = 0
        self.lock = threading.Lock()
        outer = self

        class Channels:
            def add_ai_voltage_chan(self, name: str, **kw: object) -> None:
                outer.channels.append((name, kw))

        class Timing:
            def cfg_samp_clk_timing(self, rate: float, **kw: object) -> None:
                outer.timing_args = (rate, kw)

        self.ai_channels, self.timing = Channels(), Timing()

    def start(self) -> None:
        self.started = True

    def read(self, number_of_samples_per_channel: int = 1, timeout: float = 1.0) -> list:
        time.sleep(0.002)  # the stand-in DAQ paces its blocks like a clocked one
        with self.lock:
            self.reads += 1
            noise = np.linspace(-0.01, 0.01, number_of_samples_per_channel)
            data = self.volts[:, None] + noise[None, :]
            if self.spike is not None:
                data[self.spike, 0] = 10.0
        return data.tolist()

    def stop(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


def wait_samples(sensor: NidaqForceSensor, n: int = 3) -> list:
    out: list = []
    deadline = time.monotonic() + 10
    while len(out) < n and time.monotonic() < deadline:
        out += sensor.read()
        time.sleep(0.01)  # polling with a deadline
    return out


def wait_until(condition, what: str, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what} within {timeout_s} s"
        time.sleep(0.005)  # polling with a deadline


def converts_to(sensor: NidaqForceSensor, expected: np.ndarray):
    """A condition: the newest sample read now is `expected` (N, N*mm)."""
    def check() -> bool:
        samples = sensor.read()
        return bool(samples) and np.allclose(samples[-1].as_tuple(), expected, rtol=1e-9,
                                             atol=1e-9)
    return check


def test_configures_six_diff_channels_continuous_and_converts() -> None:
    from nidaqmx.constants import AcquisitionType, TerminalConfiguration

    task = FakeTask()
    sensor = NidaqForceSensor("Dev3", CAL, 60.0, task_factory=lambda: task)
    assert isinstance(sensor, ForceSensor)
    sensor.start()
    try:
        assert task.started
        name, kw = task.channels[0]
        assert name == "Dev3/ai0:5"
        assert kw["terminal_config"] == TerminalConfiguration.DIFF
        assert (kw["min_val"], kw["max_val"]) == (-10.0, 10.0)
        rate, tkw = task.timing_args
        assert rate == 1200.0 and tkw["sample_mode"] == AcquisitionType.CONTINUOUS
        assert sensor.block == 20
        v = np.array([0.5, -0.2, 1.0, 0.3, -0.4, 0.1])
        with task.lock:
            task.volts = v
        wait_until(converts_to(sensor, M @ v), "a sample of the new volts")
        samples = wait_samples(sensor)
        np.testing.assert_allclose(samples[-1].as_tuple(), M @ v, rtol=1e-9, atol=1e-9)
        times = [s.t_s for s in samples]
        assert np.allclose(np.diff(times), 1 / 60)  # hardware-clock timestamps
        assert sensor.status().ok and sensor.status().kind == "real"
        # a tare uses only blocks sampled after it was asked for, not the 30 recent ones
        with task.lock:
            task.volts = 2 * v
        wait_until(converts_to(sensor, M @ (2 * v)), "a sample of the doubled volts")
        sensor.tare()
        np.testing.assert_allclose(sensor.bias_v, 2 * v, atol=1e-12)
        wait_until(converts_to(sensor, np.zeros(6)), "tared samples at zero")
        with task.lock:
            task.spike = 4
        wait_until(lambda: not sensor.status().ok, "saturation reported")
        assert "saturated: G4" in sensor.status().message
        with task.lock:
            task.spike = None
        wait_until(lambda: sensor.status().ok, "saturation cleared")
    finally:
        sensor.close()
    assert task.closed


def test_a_tare_without_new_blocks_fails_and_keeps_the_bias() -> None:
    class Silent(FakeTask):
        def read(self, number_of_samples_per_channel: int = 1, timeout: float = 1.0) -> list:
            raise RuntimeError("no samples: the DAQ stalls")

    sensor = NidaqForceSensor("Dev1", CAL, 60.0, task_factory=Silent)
    with pytest.raises(DeviceStateError, match="not started"):
        sensor.tare()
    sensor.start()
    try:
        with pytest.raises(DeviceStateError, match="tare needs 30 new blocks, 0 arrived"):
            sensor.tare(timeout_s=0.05)
        np.testing.assert_array_equal(sensor.bias_v, np.zeros(6))
    finally:
        sensor.close()


def test_read_errors_are_reported_and_the_task_reopened() -> None:
    tasks: list[FakeTask] = []

    class Failing(FakeTask):
        def read(self, number_of_samples_per_channel: int = 1, timeout: float = 1.0) -> list:
            raise RuntimeError("buffer overrun")

    def factory() -> FakeTask:
        tasks.append(Failing() if not tasks else FakeTask())
        return tasks[-1]

    sensor = NidaqForceSensor("Dev1", CAL, 60.0, task_factory=factory)
    sensor.start()
    try:
        deadline = time.monotonic() + 3
        seen_error = ""
        while len(tasks) < 2 and time.monotonic() < deadline:
            status = sensor.status()
            seen_error = seen_error or ("" if status.ok else status.message)
            time.sleep(0.001)  # polling with a deadline
        assert len(tasks) >= 2 and tasks[0].closed
        assert "buffer overrun" in seen_error
        wait_until(lambda: sensor.status().ok, "the reopened task reading")
        assert len(wait_samples(sensor, 2)) >= 2
    finally:
        sensor.close()


def test_missing_driver_is_a_clear_error_for_real() -> None:
    """This machine has no NI-DAQmx driver: the real nidaqmx.Task() raises DaqNotFoundError."""
    sensor = NidaqForceSensor("Dev1", CAL, 60.0)
    with pytest.raises(NidaqDriverMissing, match="NI-DAQmx driver is not installed") as info:
        sensor.start()
    message = str(info.value)
    assert "ni-daqmx" in message and "Debian 12 is not supported" in message
    assert not sensor.status().ok
    version, devices, error = driver_info()
    assert version is None and devices == [] and "NI-DAQmx driver is not installed" in error


def test_bad_values_are_refused() -> None:
    with pytest.raises(ValueError, match="ft_sensor.device"):
        NidaqForceSensor(" ", CAL)
    with pytest.raises(ValueError, match="rate_hz"):
        NidaqForceSensor("Dev1", CAL, 0.0)

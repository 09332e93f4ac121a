"""ATI F/T sensor read through an NI DAQ with nidaqmx: the ForceSensor Protocol.

Six differential voltage channels DEVICE/ai0:5 (gauges G0..G5, +/-10 V), hardware-clocked
continuous acquisition at `sample_rate_hz` (default 20 x rate_hz); a reader thread reads blocks of
sample_rate_hz / rate_hz samples (one block per output sample, paced by the DAQ clock), averages
them, and converts with the .cal matrix: FT = M @ (V - bias). tare() takes the bias from the
blocks sampled after the request (the sensor unloaded then). A block with any gauge at or above
the calibration's saturation voltage is flagged in status() (the F/T values are invalid while
it lasts). Without the NI-DAQmx driver start() raises NidaqDriverMissing: never a silent switch
to simulated data. nidaqmx is imported lazily, and `task_factory` lets tests inject a stand-in
for nidaqmx.Task.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from lumenforce.devices.ati_cal import AtiCalibration
from lumenforce.devices.protocols import (
    DeviceError,
    DeviceStateError,
    DeviceStatus,
    DeviceValueError,
    FTSample,
    require_finite,
)

INSTALL_HINT = (
    "install NI-DAQmx from NI (the 'ni-daqmx' package; on Linux `python -m nidaqmx installdriver` "
    "supports Ubuntu 22.04/24.04, RHEL 9/10 and openSUSE 15.6/16.0, on Windows NI-DAQmx from "
    "ni.com; Debian 12 is not supported), or set [ft_sensor] driver = \"simulated\"")


class NidaqDriverMissing(DeviceError):
    """The NI-DAQmx C driver is not installed (nidaqmx.errors.DaqNotFoundError)."""


class TaskLike(Protocol):
    """What the sensor uses of nidaqmx.Task (tests inject a stand-in)."""

    @property
    def ai_channels(self) -> Any: ...

    @property
    def timing(self) -> Any: ...

    def start(self) -> None: ...

    def read(self, number_of_samples_per_channel: int = ..., timeout: float = ...) -> Any: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


def _default_task() -> TaskLike:
    import nidaqmx

    task: TaskLike = nidaqmx.Task("lumenforce_ft")
    return task


def describe_daq_error(exc: BaseException, device: str) -> DeviceError:
    """A DeviceError of a nidaqmx failure: the missing driver (DaqNotFoundError, which is not a
    DaqError), an unsupported OS, or a DaqError with its code."""
    name = type(exc).__name__
    if name == "DaqNotFoundError":
        return NidaqDriverMissing(
            f"ft_sensor: the NI-DAQmx driver is not installed on this machine ({exc}); "
            f"{INSTALL_HINT}")
    if name == "DaqNotSupportedError":
        return NidaqDriverMissing(f"ft_sensor: NI-DAQmx is not supported on this OS ({exc})")
    code = getattr(exc, "error_code", None)
    if code == -200220:
        return DeviceError(f"ft_sensor.device: DAQ device {device!r} not found (DAQmx error "
                           f"{code}); check the name in NI MAX / `nidaqmx` System.devices")
    suffix = f" (DAQmx error {code})" if code is not None else ""
    return DeviceError(f"ft_sensor: DAQ {device!r} failed: {exc}{suffix}")


def driver_info() -> tuple[str | None, list[str], str | None]:
    """(driver version, device names "Dev1 (USB-6211)", error) of the local NI-DAQmx system;
    the error is a message with what to install when the driver is missing."""
    try:
        import nidaqmx.system
    except ImportError as exc:
        return None, [], f"the nidaqmx Python package is missing ({exc}): pip install nidaqmx"
    try:
        system = nidaqmx.system.System.local()
        v = system.driver_version
        version = f"{v.major_version}.{v.minor_version}.{v.update_version}"
        devices = [f"{d.name} ({d.product_type})" for d in system.devices]
    except Exception as exc:  # nidaqmx.errors.Error and anything the C library raises
        return None, [], str(describe_daq_error(exc, "?"))
    return version, devices, None


class NidaqForceSensor:
    """ATI F/T over NI-DAQmx (see the module docstring). Call start(), then read()."""

    def __init__(self, device: str, calibration: AtiCalibration, rate_hz: float = 60.0, *,
                 sample_rate_hz: float | None = None, tare_blocks: int = 30,
                 buffer_s: float = 5.0, task_factory: Callable[[], TaskLike] | None = None,
                 clock: Callable[[], float] = time.monotonic, name: str = "ft_sensor") -> None:
        self.device = device.strip()
        if not self.device:
            raise DeviceValueError("ft_sensor.device", "must name the DAQ device, e.g. 'Dev1'")
        self.calibration = calibration
        self._rate_hz = require_finite("ft_sensor.rate_hz", rate_hz)
        if self._rate_hz <= 0:
            raise DeviceValueError("ft_sensor.rate_hz", f"must be > 0, got {rate_hz}")
        fs = self._rate_hz * 20 if sample_rate_hz is None else sample_rate_hz
        self.sample_rate_hz = require_finite("sample_rate_hz", fs)
        self.block = max(1, round(self.sample_rate_hz / self._rate_hz))
        if tare_blocks < 1:
            raise DeviceValueError("tare_blocks", f"must be >= 1, got {tare_blocks}")
        self.name = name
        self._task_factory = task_factory or _default_task
        self._clock = clock
        self._buffer_s = buffer_s
        self._lock = threading.Lock()
        self._ingested = threading.Condition(self._lock)  # notified on every new block
        self._blocks_total = 0  # blocks ingested since construction (survives reopening)
        self._samples: deque[FTSample] = deque(maxlen=max(1, int(buffer_s * self._rate_hz)))
        self._recent_v: deque[np.ndarray] = deque(maxlen=tare_blocks)
        self._bias_v = np.zeros(6)
        self._task: TaskLike | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error: str | None = None
        self._saturated: list[int] = []
        self._saturated_blocks = 0
        self._blocks = 0
        self._t0_s = 0.0

    @property
    def rate_hz(self) -> float:
        return self._rate_hz

    @property
    def channels(self) -> str:
        return f"{self.device}/ai0:5"

    @property
    def bias_v(self) -> np.ndarray:
        with self._lock:
            return self._bias_v.copy()

    def _open(self) -> TaskLike:
        """A started, configured task (DeviceError naming the cause when it cannot be)."""
        try:
            from nidaqmx.constants import AcquisitionType, TerminalConfiguration
        except ImportError as exc:
            raise DeviceError(f"ft_sensor: the nidaqmx package is missing ({exc}): "
                              "pip install nidaqmx") from None
        task: TaskLike | None = None
        lo, hi = self.calibration.volts_range
        try:
            task = self._task_factory()
            task.ai_channels.add_ai_voltage_chan(
                self.channels, terminal_config=TerminalConfiguration.DIFF,
                min_val=min(lo, -hi), max_val=hi)
            task.timing.cfg_samp_clk_timing(
                self.sample_rate_hz, sample_mode=AcquisitionType.CONTINUOUS,
                samps_per_chan=int(self.sample_rate_hz * self._buffer_s))
            task.start()
        except Exception as exc:
            if task is not None:
                try:
                    task.close()
                except Exception:  # noqa: BLE001 - already failing; report the first error
                    pass
            if isinstance(exc, DeviceError):
                raise
            raise describe_daq_error(exc, self.device) from exc
        return task

    def start(self) -> None:
        """Open the DAQ task and start the reader thread (raises DeviceError / NidaqDriverMissing;
        nothing is simulated instead)."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._task = self._open()
        self._t0_s = self._clock()
        self._blocks = 0
        self._error = None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="lumenforce-nidaq-ft",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        backoff_s = 0.5
        while not self._stop.is_set():
            task = self._task
            if task is None:
                try:
                    self._task = task = self._open()
                    self._t0_s, self._blocks = self._clock(), 0
                    with self._lock:
                        self._error = None
                    backoff_s = 0.5
                except DeviceError as exc:
                    with self._lock:
                        self._error = f"{exc} (retrying every {backoff_s:.1f} s)"
                    self._stop.wait(backoff_s)
                    backoff_s = min(10.0, backoff_s * 2)
                    continue
            try:
                data = task.read(number_of_samples_per_channel=self.block, timeout=1.0)
                self._ingest(np.asarray(data, dtype=float))
            except Exception as exc:
                if self._stop.is_set():
                    return
                err = describe_daq_error(exc, self.device)
                with self._lock:
                    self._error = f"{err}; reopening the task"
                self._task = None
                try:
                    task.stop()
                    task.close()
                except Exception:  # noqa: BLE001 - the task is being discarded
                    pass
                self._stop.wait(0.2)

    def _ingest(self, data: np.ndarray) -> None:
        if data.ndim == 1:
            data = data.reshape(6, -1)
        if data.shape[0] != 6 or data.shape[1] < 1:
            raise DeviceError(f"ft_sensor: expected 6 channels of samples, got {data.shape}")
        volts = data.mean(axis=1)
        sat = self.calibration.saturated(data).any(axis=1)
        self._blocks += 1
        t_s = self._t0_s + self._blocks * self.block / self.sample_rate_hz
        with self._lock:
            self._recent_v.append(volts)
            ft = self.calibration.convert(volts, self._bias_v)
            self._samples.append(FTSample(t_s, *(float(v) for v in ft)))
            self._saturated = [int(i) for i in np.flatnonzero(sat)]
            if self._saturated:
                self._saturated_blocks += 1
            self._error = None
            self._blocks_total += 1
            self._ingested.notify_all()

    def read(self) -> list[FTSample]:
        """All samples since the previous read, oldest first (DeviceStateError while the DAQ
        is failing or before start())."""
        with self._lock:
            if self._thread is None:
                raise DeviceStateError("ft_sensor: not started")
            if self._error is not None:
                raise DeviceStateError(self._error)
            out = list(self._samples)
            self._samples.clear()
        return out

    def tare(self, timeout_s: float | None = None) -> None:
        """Bias = the mean gauge volts of tare_blocks blocks sampled after this call (the
        wire must be unloaded now; blocks from before the request are never used). Waits
        for them, at most timeout_s (default: their duration + 2 s); DeviceStateError if
        they do not arrive, the bias then unchanged."""
        needed = self._recent_v.maxlen or 1
        wait_s = needed / self._rate_hz + 2.0 if timeout_s is None else timeout_s
        with self._ingested:
            if self._thread is None:
                raise DeviceStateError("ft_sensor: not started; no samples to tare from")
            first = self._blocks_total
            if not self._ingested.wait_for(lambda: self._blocks_total - first >= needed,
                                           timeout=wait_s):
                raise DeviceStateError(
                    f"ft_sensor: tare needs {needed} new blocks, {self._blocks_total - first} "
                    f"arrived in {wait_s:.1f} s" + (f" ({self._error})" if self._error else ""))
            self._bias_v = np.mean(list(self._recent_v)[-needed:], axis=0)

    def status(self) -> DeviceStatus:
        with self._lock:
            if self._thread is None:
                return DeviceStatus(self.name, "real", False, "not started")
            if self._error is not None:
                return DeviceStatus(self.name, "real", False, self._error)
            if self._saturated:
                gauges = ", ".join(f"G{i}" for i in self._saturated)
                return DeviceStatus(self.name, "real", False,
                                    f"saturated: {gauges} at +/-{self.calibration.saturation_v:.2f}"
                                    " V; F/T values invalid (reduce the load)")
            return DeviceStatus(self.name, "real", True,
                                f"{self.channels} at {self.sample_rate_hz:g} Hz, "
                                f"{self.block} samples/avg, cal {self.calibration.serial}")

    def close(self) -> None:
        self._stop.set()
        task, self._task = self._task, None
        if task is not None:
            try:
                task.stop()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if task is not None:
            try:
                task.close()
            except Exception:  # noqa: BLE001
                pass


class UnavailableForceSensor:
    """The configured F/T sensor could not be opened: status not ok with the reason, read()
    raises it (the service runs and shows the sensor unavailable; no simulated data)."""

    def __init__(self, message: str, rate_hz: float = 60.0, name: str = "ft_sensor") -> None:
        self.message = message
        self.name = name
        self._rate_hz = rate_hz

    @property
    def rate_hz(self) -> float:
        return self._rate_hz

    def read(self) -> list[FTSample]:
        raise DeviceStateError(f"unavailable: {self.message}")

    def tare(self) -> None:
        raise DeviceStateError(f"unavailable: {self.message}")

    def status(self) -> DeviceStatus:
        return DeviceStatus(self.name, "real", False, f"unavailable: {self.message}")

    def close(self) -> None:
        pass

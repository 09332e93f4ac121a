"""The F/T sensor's tare, applied to its samples: the mean of the unloaded samples over
`duration_s` becomes the bias every later sample is reduced by.

Done on the wrench, not in the driver, so that every sensor (simulated, twin, NI DAQ) gets the
same tare and both values stay at hand: the tared sample and the bias used (raw = tared +
bias) go to the websocket and to resultant.csv. For a linear calibration (the ATI matrix:
FT = M (V - b)) subtracting the mean wrench is the same as subtracting the mean gauge volts.

Thread-safe: the device worker feeds samples, a REST handler (or the trial start) asks for a
tare and waits on its event.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field, replace

import numpy as np

from .protocols import FTSample

BIAS_KEYS = ("fx_N", "fy_N", "fz_N", "tx_Nmm", "ty_Nmm", "tz_Nmm")


@dataclass
class TareRequest:
    """One tare being taken: done is set when it is (bias and samples filled in), or failed
    (error says why)."""

    duration_s: float
    done: threading.Event = field(default_factory=threading.Event)
    samples: list[tuple[float, ...]] = field(default_factory=list)
    first_t_s: float | None = None
    bias: tuple[float, ...] | None = None
    error: str = ""


@dataclass(frozen=True)
class TareState:
    """The bias now subtracted (N, N*mm; zeros before any tare), when it was taken (unix s,
    None: never), from how many samples over how long, and whether one is being taken."""

    bias: tuple[float, ...]
    tared_unix_s: float | None
    samples: int
    duration_s: float
    pending: bool

    def as_dict(self) -> dict[str, object]:
        return {"bias": dict(zip(BIAS_KEYS, self.bias, strict=True)),
                "tared_unix_s": self.tared_unix_s, "samples": self.samples,
                "duration_s": self.duration_s, "pending": self.pending}


class FTTare:
    """The bias and the tares in progress; `feed` returns the samples tared."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._bias: tuple[float, ...] = (0.0,) * 6
        self._tared_unix_s: float | None = None
        self._samples = 0
        self._duration_s = 0.0
        self._request: TareRequest | None = None

    def state(self) -> TareState:
        with self._lock:
            return TareState(self._bias, self._tared_unix_s, self._samples, self._duration_s,
                             self._request is not None)

    def begin(self, duration_s: float) -> TareRequest:
        """Start averaging the samples fed from now on for duration_s (a tare already being
        taken is joined, not restarted)."""
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"tare duration_s {duration_s!r}: must be > 0")
        with self._lock:
            if self._request is None:
                self._request = TareRequest(float(duration_s))
            return self._request

    def cancel(self, request: TareRequest, error: str) -> None:
        """Give up a tare (no samples came): the old bias stays."""
        with self._lock:
            if self._request is request:
                self._request = None
        if not request.done.is_set():
            request.error = error
            request.done.set()

    def feed(self, samples: list[FTSample], unix_s: float
             ) -> list[tuple[FTSample, tuple[float, ...]]]:
        """Raw samples in (sensor order); each out tared, with the bias it was tared by. A
        tare in progress takes the raw samples until they span its duration; its mean is the
        bias from the next sample on (the samples it averaged keep the old one)."""
        out: list[tuple[FTSample, tuple[float, ...]]] = []
        finished: TareRequest | None = None
        with self._lock:
            for sample in samples:
                bias = self._bias
                request = self._request
                if request is not None:
                    if request.first_t_s is None:
                        request.first_t_s = sample.t_s
                    request.samples.append(sample.as_tuple())
                    span = sample.t_s - request.first_t_s
                    if span >= request.duration_s:
                        mean = np.mean(np.array(request.samples), axis=0)
                        request.bias = tuple(float(v) for v in mean)
                        self._bias, self._tared_unix_s = request.bias, float(unix_s)
                        self._samples, self._duration_s = len(request.samples), span
                        self._request, finished = None, request
                out.append((_minus(sample, bias), bias))
        if finished is not None:
            finished.done.set()
        return out


def _minus(sample: FTSample, bias: tuple[float, ...]) -> FTSample:
    if not any(bias):
        return sample
    return replace(sample, fx_N=sample.fx_N - bias[0], fy_N=sample.fy_N - bias[1],
                   fz_N=sample.fz_N - bias[2], tx_Nmm=sample.tx_Nmm - bias[3],
                   ty_Nmm=sample.ty_Nmm - bias[4], tz_Nmm=sample.tz_Nmm - bias[5])

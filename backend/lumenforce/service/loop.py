"""The live loop: capture -> segment -> solve -> publish, off the event loop, newest frame wins.

Two threads. The frame worker takes the newest frame from the camera (stale ones are dropped
by the camera's newest-wins grab), analyses it with the robot's present rotation, publishes
the "frame" message, checks the CF limit (the cf_limit alarm, red when a contact's estimate
exceeds it, amber "may exceed" when only the upper bound of a contact's 90 % interval does;
the `on_cf` / `on_cf_interval` callbacks), credits the
contacts to the wall force map and hands the rows to the recorder while a trial records. The
device worker reads the F/T sensor at its rate ("ft" messages, every sample recorded), the
robot at robot_rate_hz ("robot"), and sends the downscaled JPEG, the CF map and the health at
their rates. A device that raises is reported (alarm + health + `on_device_error`) and
retried every retry_s; the loop goes on. Nothing here blocks on a client or the database.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from lumenforce.clock import SYSTEM_CLOCK, Clock
from lumenforce.io.trial_files import WITH_FORCES

from ..analysis.config import TrialConfig
from ..analysis.pipeline import FrameAnalyzer, FrameResult, build_analyzer
from ..core.cf_map import WallForceMap
from ..devices.ft_tare import FTTare
from ..devices.protocols import Camera, ForceSensor, Frame, RobotTelemetry
from ..values import plain
from . import messages as msg
from .config import LiveConfig, RigConfig
from .hub import Hub
from .live_analysis import Analysis, AnalyzerView, make_analysis


class RecorderLike(Protocol):
    """What the loop needs of H1's Recorder (thread-safe adds)."""

    def add_frame(self, trial_id: int, frame_row: dict[str, Any],
                  contacts: list[dict[str, Any]]) -> None: ...

    def add_resultant(self, trial_id: int, row: dict[str, Any]) -> None: ...

    def add_robot(self, trial_id: int, row: dict[str, Any]) -> None: ...

    def add_image(self, trial_id: int, frame: int, message_json: str) -> None: ...


class AnalyzerRecipe:
    """A picklable FrameAnalyzer factory of a trial config and a roadmap (an image, or a
    callable giving it; called again when the analysis must restart, e.g. after a roadmap
    recapture). Pickled (for the analysis process) it carries the roadmap image."""

    def __init__(self, config: TrialConfig,
                 roadmap_gray: np.ndarray | Callable[[], np.ndarray]) -> None:
        self.config = config
        self.roadmap_gray = roadmap_gray

    def roadmap(self) -> np.ndarray:
        return (self.roadmap_gray() if callable(self.roadmap_gray)
                else np.asarray(self.roadmap_gray))

    def __call__(self) -> FrameAnalyzer:
        config = self.config
        return build_analyzer(self.roadmap(), config.calibration, config.base.point_px,
                              config.guidewire, config.segmentation, config.model)

    def __getstate__(self) -> dict[str, Any]:
        return {"config": self.config, "roadmap_gray": self.roadmap()}


def analyzer_factory(config: TrialConfig,
                     roadmap_gray: np.ndarray | Callable[[], np.ndarray]) -> AnalyzerRecipe:
    """The FrameAnalyzer factory of a trial config and a roadmap source."""
    return AnalyzerRecipe(config, roadmap_gray)


def _percentile(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(values), q)) if len(values) else None


class _Alarm:
    """One alarm's state: active since when (at its present level), its last message and
    level (the cf_limit alarm's "red" or "amber"; None for the others)."""

    def __init__(self) -> None:
        self.active = False
        self.since_unix_s: float | None = None
        self.message = ""
        self.level: str | None = None


def may_exceed(contacts: Sequence[dict[str, Any]], cf_limit_N: float
               ) -> dict[str, Any] | None:
    """The contact whose upper bound of its 90 % CF interval (f_hi_N) passes cf_limit_N
    the most (None when none does; an unknown bound, NaN, never does)."""
    top: dict[str, Any] | None = None
    for contact in contacts:
        hi = contact.get("f_hi_N")
        if (isinstance(hi, float | int) and math.isfinite(hi) and hi > cf_limit_N
                and (top is None or hi > top["f_hi_N"])):
            top = contact
    return top


def max_upper(contacts: Sequence[dict[str, Any]]) -> float:
    """The largest known upper bound f_hi_N of the contacts (NaN when none is known)."""
    known = [float(c["f_hi_N"]) for c in contacts
             if isinstance(c.get("f_hi_N"), float | int) and math.isfinite(c["f_hi_N"])]
    return max(known, default=math.nan)


KEEP_UP_FRACTION = 0.9  # analysing fewer than this share of the camera's frames: falling behind


def throughput(loop_fps: float | None, camera_fps: float | None,
               analyze_p50_ms: float | None) -> dict[str, Any]:
    """Whether the loop keeps up with the camera, and what limits it when not: the analysis
    when a frame's median analysis takes most of the camera's frame period, else "loop": the
    rest of it (publishing, recording, the interpreter shared with the server). The newest
    frame always wins; this says how many are analysed."""
    if loop_fps is None or camera_fps is None or camera_fps <= 0:
        return {"analysed_fraction": None, "keeping_up": None, "limited_by": None}
    fraction = min(1.0, loop_fps / camera_fps)
    if fraction >= KEEP_UP_FRACTION:
        return {"analysed_fraction": fraction, "keeping_up": True, "limited_by": None}
    period_ms = 1e3 / camera_fps
    limited = ("analysis" if analyze_p50_ms is not None
               and analyze_p50_ms >= KEEP_UP_FRACTION * period_ms else "loop")
    return {"analysed_fraction": fraction, "keeping_up": False, "limited_by": limited}


class LiveLoop:
    """The live engine. camera/ft_sensor: device Protocols; analyzer_factory() -> a fresh
    FrameAnalyzer; hub: where messages go; recorder: RecorderLike or None;
    robot_telemetry_fn() -> RobotTelemetry (the rotation for the analysis; None: no robot).

    config: the rig config, for [live] and [safety] cf_limit_N (live and cf_limit_N, when
    given, win); live: [live] settings (JPEG, decimation, CF map); cf_limit_N: the CF alarm
    threshold (N, default 0.3);
    on_cf(max_f_N, over_limit): called for every analysed frame with a force estimate;
    on_cf_interval(max_f_N, over_limit, max_f_hi_N): as on_cf, with the largest known upper
    bound of the contacts' 90 % intervals (NaN: none known), for the jog's stop_on="upper";
    frame_unix_s(frame): when the frame was taken (default: the camera's captured_unix_s);
    robot_flags() -> {"jog_active", "estop", "insert_blocked"} for the robot messages;
    wall_mm: the wall polylines of the CF map (default: the analyzer's vessel boundary);
    on_device_error(device, message | None): a device failed (message) or recovered (None);
    mm_per_px: (x, y) scale of the frame for the image message (default from the analyzer);
    clock: what the loop reads (monotonic and unix s) and waits on, device time aside;
    analysis: where frames are analysed, "process" (a worker process: analyzer_factory must
    pickle) or "thread" (the frame worker's own); default [live] analysis.
    """

    def __init__(self, camera: Camera, analyzer_factory: Callable[[], FrameAnalyzer], hub: Hub,
                 recorder: RecorderLike | None = None,
                 robot_telemetry_fn: Callable[[], RobotTelemetry] | None = None,
                 ft_sensor: ForceSensor | None = None, *, config: RigConfig | None = None,
                 live: LiveConfig | None = None, cf_limit_N: float | None = None,
                 on_cf: Callable[[float, bool], None] | None = None,
                 on_cf_interval: Callable[[float, bool, float], None] | None = None,
                 frame_unix_s: Callable[[Frame], float] | None = None,
                 robot_flags: Callable[[], dict[str, Any]] | None = None,
                 wall_mm: Sequence[np.ndarray] | None = None,
                 on_device_error: Callable[[str, str | None], None] | None = None,
                 mm_per_px: tuple[float, float] | None = None,
                 robot_rate_hz: float = 20.0, health_rate_hz: float = 1.0,
                 retry_s: float = 0.5, stats_window: int = 600,
                 clock: Clock = SYSTEM_CLOCK, analysis: str | None = None) -> None:
        self._clock = clock
        self.camera = camera
        self.analyzer_factory = analyzer_factory
        self.hub = hub
        self.recorder = recorder
        self.robot_telemetry_fn = robot_telemetry_fn
        self.ft_sensor = ft_sensor
        self._last_recorded_image: int | None = None  # the frame of the last replay image
        self.tare = FTTare()  # the service's tare of ft_sensor's samples (runtime.tare_ft)
        self.live = live or (config.live if config is not None else LiveConfig())
        if cf_limit_N is None:
            cf_limit_N = config.safety.cf_limit_N if config is not None else 0.3
        self.cf_limit_N = float(cf_limit_N)
        self.on_cf = on_cf
        self.on_cf_interval = on_cf_interval
        self.frame_unix_s = frame_unix_s
        self.robot_flags_fn = robot_flags
        self.on_device_error = on_device_error
        self.robot_rate_hz = robot_rate_hz
        self.health_rate_hz = health_rate_hz
        self.retry_s = retry_s
        self._mm_per_px = mm_per_px
        self._walls = None if wall_mm is None else [np.asarray(p, float) for p in wall_mm]
        self.analysis_mode = analysis or self.live.analysis
        self._analysis: Analysis | None = None
        self._view: AnalyzerView | None = None  # of the analyzer frames are analysed with
        self._rebuild = threading.Event()
        self._cf_map: WallForceMap | None = None
        self._map_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._recording: int | None = None
        self._alarms: dict[tuple[str, str], _Alarm] = {}
        self._alarm_lock = threading.Lock()
        self._last_image: tuple[int, np.ndarray] | None = None
        self._received = threading.Condition()  # frame_after() waits for a frame on it
        self._last_received: tuple[Frame, float] | None = None  # (frame, captured unix s)
        self._last_robot_t_s: float | None = None  # device time of the last telemetry row
        # for the monitoring watchdog: what the frame worker does since when (monotonic s),
        # and when it last published an analysed frame (plain attributes: no lock to wait on)
        self._stage: tuple[str, float] = ("not started", clock.monotonic())
        self.last_published_s: float | None = None
        self._dropped_seen = 0  # recorder rows dropped by its bound, as last seen
        self.latest_result: FrameResult | None = None
        # statistics (written by the frame worker, read by anyone)
        self._latency_ms: deque[float] = deque(maxlen=stats_window)
        self._analyze_ms: deque[float] = deque(maxlen=stats_window)
        self._done_unix: deque[float] = deque(maxlen=stats_window)
        self._frame_t: deque[tuple[int, float]] = deque(maxlen=stats_window)
        self.frames = 0
        self.dropped_frames = 0
        self.ft_samples = 0
        self.errors: dict[str, int] = {}
        self.last_error = ""
        self._last_index: int | None = None

    # --- control ----------------------------------------------------------------------------
    @property
    def recording_trial_id(self) -> int | None:
        """The trial rows are recorded for (None: not recording); a new id resets the CF map."""
        return self._recording

    @recording_trial_id.setter
    def recording_trial_id(self, trial_id: int | None) -> None:
        if trial_id is not None and trial_id != self._recording:
            self.reset_cf_map()
        self._recording = trial_id

    def start_recording(self, trial_id: int) -> None:
        """Send rows to trial_id from now on (the CF map starts afresh)."""
        self.recording_trial_id = trial_id

    def stop_recording(self) -> None:
        """Stop sending rows."""
        self._recording = None

    def set_cf_limit(self, cf_limit_N: float) -> None:
        """A new CF alarm threshold (N), used from the next frame."""
        if not (math.isfinite(cf_limit_N) and cf_limit_N > 0):
            raise ValueError(f"cf_limit_N must be a finite number > 0, got {cf_limit_N!r}")
        self.cf_limit_N = float(cf_limit_N)

    def set_analyzer_factory(self, factory: Callable[[], FrameAnalyzer]) -> None:
        """Analyse with factory()'s analyzer from the next frame on."""
        self.analyzer_factory = factory
        self._rebuild.set()

    def reset_cf_map(self) -> None:
        with self._map_lock:
            if self._cf_map is not None:
                self._cf_map.reset()

    def rebuild_analyzer(self) -> None:
        """Restart the analysis with a fresh analyzer_factory() (new calibration, profile,
        segmentation or roadmap) before the next frame."""
        self._rebuild.set()

    def start(self) -> None:
        """Start the frame and device workers (idempotent)."""
        if any(t.is_alive() for t in self._threads):
            return
        self._stop.clear()
        self._view = None
        self._threads = [threading.Thread(target=self._frame_worker, name="lumenforce-frames",
                                          daemon=True),
                         threading.Thread(target=self._device_worker,
                                          name="lumenforce-devices", daemon=True)]
        for thread in self._threads:
            thread.start()

    def close(self, timeout_s: float = 3.0) -> None:
        """Stop the workers (a frame being analysed is finished first)."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout_s)
        self._threads = []
        analysis, self._analysis = self._analysis, None
        if analysis is not None:
            analysis.close()

    @property
    def running(self) -> bool:
        return bool(self._threads) and all(t.is_alive() for t in self._threads)

    # --- reporting --------------------------------------------------------------------------
    def _error(self, where: str, exc: BaseException) -> None:
        self.errors[where] = self.errors.get(where, 0) + 1
        self.last_error = f"{where}: {type(exc).__name__}: {exc}"

    def _set_alarm(self, kind: str, device: str | None, active: bool, message: str,
                   level: str | None = None, republish: bool = True) -> None:
        """Publish an alarm on a change of state or level (or of message while active,
        unless republish is False: then the new message is only kept, for alarms()); the
        since time is when it became active at its present level."""
        level = level if active else None
        with self._alarm_lock:
            alarm = self._alarms.setdefault((kind, device or ""), _Alarm())
            if alarm.active == active and (not active or alarm.level == level):
                if not active or alarm.message == message:
                    return
                if not republish:
                    alarm.message = message
                    return
            if active and (not alarm.active or alarm.level != level):
                alarm.since_unix_s = self._clock.time()
            alarm.active, alarm.message, alarm.level = active, message, level
            since = alarm.since_unix_s
        self.hub.publish(msg.alarm_message(kind, active, message, since, device, level))
        if kind == "device" and device is not None and self.on_device_error is not None:
            try:
                self.on_device_error(device, message if active else None)
            except Exception as exc:
                self._error("on_device_error", exc)

    def alarms(self) -> list[dict[str, Any]]:
        """Every alarm's state."""
        with self._alarm_lock:
            return [{"kind": k, "device": d or None, "active": a.active, "message": a.message,
                     "since_unix_s": a.since_unix_s,
                     **({"level": a.level} if a.level is not None else {})}
                    for (k, d), a in self._alarms.items()]

    def stats(self) -> dict[str, Any]:
        """Loop rate (frames/s over the window), camera rate (from frame times), dropped
        frames, capture->publish latency and analysis time percentiles (ms)."""
        done = list(self._done_unix)
        ft = list(self._frame_t)
        loop_fps = ((len(done) - 1) / (done[-1] - done[0])
                    if len(done) >= 2 and done[-1] > done[0] else None)
        camera_fps = ((ft[-1][0] - ft[0][0]) / (ft[-1][1] - ft[0][1])
                      if len(ft) >= 2 and ft[-1][1] > ft[0][1] else None)
        latency, analyze = list(self._latency_ms), list(self._analyze_ms)
        return {"frames": self.frames, "dropped_frames": self.dropped_frames,
                "loop_fps": loop_fps, "camera_fps": camera_fps,
                **throughput(loop_fps, camera_fps, _percentile(analyze, 50)),
                "latency_p50_ms": _percentile(latency, 50),
                "latency_p99_ms": _percentile(latency, 99),
                "analyze_p50_ms": _percentile(analyze, 50),
                "analyze_p99_ms": _percentile(analyze, 99),
                "ft_samples": self.ft_samples, "errors": dict(self.errors),
                "last_error": self.last_error, "running": self.running,
                "analysis": self.analysis_mode,
                "analysis_pid": None if self._analysis is None else self._analysis.pid}

    def health(self) -> dict[str, Any]:
        """Stats, every device's status and the recorder's health, for /api/health."""
        devices = []
        for device in (self.camera, self.ft_sensor):
            if device is None:
                continue
            try:
                status = device.status()
                devices.append({"name": status.name, "kind": status.kind, "ok": status.ok,
                                "message": status.message})
            except Exception as exc:
                devices.append({"name": type(device).__name__, "kind": "real", "ok": False,
                                "message": f"status failed: {exc}"})
        recorder: dict[str, Any] | None = None
        health_fn = getattr(self.recorder, "health", None)
        if callable(health_fn):
            try:
                recorder = health_fn()
            except Exception as exc:
                recorder = {"error": str(exc)}
        return {"loop": self.stats(), "devices": devices, "recorder": recorder,
                "recording_trial": self._recording, "clients": self.hub.clients}

    # --- frame worker -----------------------------------------------------------------------
    def _next_frame(self) -> Frame | None:
        self.camera.wait_frame(0.1)
        return self.camera.grab()

    def stage(self) -> str:
        """What the frame worker is doing and for how long (for the monitoring watchdog)."""
        name, since = self._stage
        return f"{name} for {self._clock.monotonic() - since:.1f} s"

    def set_monitor_alarm(self, active: bool, message: str) -> None:
        """The monitoring watchdog's alarm (published like the others)."""
        self._set_alarm("monitor", None, active, message)

    def _frame_worker(self) -> None:
        while not self._stop.is_set():
            self._stage = ("waiting for a camera frame", self._clock.monotonic())
            try:
                frame = self._next_frame()
            except Exception as exc:
                self._error("camera", exc)
                self._set_alarm("device", "camera", True, f"camera failed: {exc}")
                self._clock.wait(self._stop, self.retry_s)
                continue
            self._set_alarm("device", "camera", False, "camera ok")
            if frame is None:
                continue
            try:
                self._process(frame)
            except Exception as exc:  # a bug in one frame must not stop the loop
                self._error("analysis", exc)
                self._view = None  # restart the analysis from a clean state
                self._clock.wait(self._stop, 0.05)

    def frame_after(self, after_unix_s: float, timeout_s: float) -> Frame | None:
        """The first camera frame the loop receives that was captured at or after
        after_unix_s (unix s), waiting up to timeout_s; None when none came (a roadmap
        recapture takes its image so, without taking frames from the loop)."""
        def fresh() -> bool:
            return self._last_received is not None and self._last_received[1] >= after_unix_s
        with self._received:
            if not self._received.wait_for(fresh, timeout_s):
                return None
            assert self._last_received is not None
            return self._last_received[0]

    def _analysis_now(self) -> Analysis:
        """The analysis, with an analyzer of the present factory (built when asked to)."""
        analysis = self._analysis
        if analysis is None:  # in the frame worker: a first start may take seconds
            self._stage = (f"starting the analysis ({self.analysis_mode})",
                           self._clock.monotonic())
            analysis = self._analysis = make_analysis(
                self.analysis_mode, self.live.centerline_step_mm, self._stop)
            if self._stop.is_set():  # closed meanwhile: nobody else would close it
                self._analysis = None
                analysis.close()
                raise RuntimeError("the live loop was closed while its analysis started")
        if self._rebuild.is_set() or self._view is None:
            self._rebuild.clear()
            self._stage = ("building the analyzer", self._clock.monotonic())
            self._view = None
            view = analysis.rebuild(self.analyzer_factory)
            self._view = view
            with self._map_lock:
                if self._cf_map is None or self._walls is None:
                    walls = self._walls
                    self._cf_map = (WallForceMap(walls, self.live.cf_map_bin_mm)
                                    if walls is not None else WallForceMap.from_points(
                                        view.boundary_mm, self.live.cf_map_bin_mm))
        return analysis

    def _rotation(self) -> float | None:
        if self.robot_telemetry_fn is None:
            return None
        try:
            return float(self.robot_telemetry_fn().rotation_deg)
        except Exception as exc:
            self._error("robot", exc)
            return None

    def _process(self, frame: Frame) -> None:
        captured = (self.frame_unix_s(frame) if self.frame_unix_s is not None
                    else self.camera.captured_unix_s(frame))
        self._stage = (f"analysing frame {frame.index}", self._clock.monotonic())
        with self._received:
            self._last_received = (frame, captured)
            self._received.notify_all()
        analysis = self._analysis_now()
        rotation = self._rotation()
        self._stage = (f"analysing frame {frame.index}", self._clock.monotonic())
        live = analysis.analyze(frame.image, frame.index, frame.t_s, rotation)
        result = live.result
        self._last_image = (frame.index, frame.image)
        ok = result.status in WITH_FORCES  # a suspect frame's force still raises the alarm
        over = ok and math.isfinite(result.max_f_N) and result.max_f_N > self.cf_limit_N
        trial = self._recording
        latency_ms = 1e3 * (self._clock.time() - captured)
        self._stage = (f"publishing frame {frame.index}", self._clock.monotonic())
        published = self.hub.publish(msg.frame_message(
            result, captured_unix_s=captured, latency_ms=latency_ms,
            centerline_mm=live.centerline_mm, stress=result.stress_MPa if ok else None,
            over_limit=over, recording_trial=trial,
            source_frame=frame.index if frame.source_frame is None else frame.source_frame))
        self.last_published_s = self._clock.monotonic()
        self.latest_result = result
        self._record_stats(frame, latency_ms, result.seconds)
        if ok and math.isfinite(result.max_f_N):
            self._cf_alarm(result, over)
            if self.on_cf is not None:
                try:
                    self.on_cf(float(result.max_f_N), over)
                except Exception as exc:
                    self._error("on_cf", exc)
            if self.on_cf_interval is not None:
                try:
                    self.on_cf_interval(float(result.max_f_N), over,
                                        max_upper(result.contacts))
                except Exception as exc:
                    self._error("on_cf", exc)
        if ok and result.contacts:
            with self._map_lock:
                if self._cf_map is not None:
                    xyf = np.array([[c["x_mm"], c["y_mm"], c["f_N"]] for c in result.contacts],
                                   dtype=float)
                    self._cf_map.add(xyf[:, 0], xyf[:, 1], xyf[:, 2])
        if trial is not None and self.recorder is not None:
            try:
                # with the message drawn, so that the replay draws it again
                self.recorder.add_frame(trial, {**msg.frame_row(result, latency_ms),
                                                "message_json": published.text},
                                        msg.contact_rows(result))
            except Exception as exc:
                self._error("recorder", exc)

    def _cf_alarm(self, result: FrameResult, over: bool) -> None:
        """The cf_limit alarm of a frame with a force estimate: red when the estimate is
        over the limit, amber when only a contact's upper bound (f_hi_N) is, else off."""
        limit = self.cf_limit_N
        if over:
            self._set_alarm("cf_limit", None, True,
                            f"contact force above the limit {limit:g} N", "red")
            return
        top = may_exceed(result.contacts, limit)
        if top is None:
            self._set_alarm("cf_limit", None, False, f"contact force within the limit {limit:g} N")
            return
        # not republished while amber as the values move (the dashboard draws them from the
        # frames; every cf_limit alarm message makes it ask for the jog state again)
        self._set_alarm("cf_limit", None, True,
                        msg.may_exceed_text(float(top["f_N"]), float(top["f_hi_N"]), limit,
                                            top.get("contact_id")), "amber", republish=False)

    def _record_stats(self, frame: Frame, latency_ms: float, seconds: float) -> None:
        if self._last_index is not None and frame.index > self._last_index + 1:
            self.dropped_frames += frame.index - self._last_index - 1
        self._last_index = frame.index
        self.frames += 1
        self._latency_ms.append(latency_ms)
        self._analyze_ms.append(1e3 * seconds)
        self._done_unix.append(self._clock.time())
        self._frame_t.append((frame.index, frame.t_s))

    # --- device worker ----------------------------------------------------------------------
    def _device_worker(self) -> None:
        ft_period = 1.0 / (self.ft_sensor.rate_hz if self.ft_sensor is not None else 60.0)
        tasks: list[tuple[float, Callable[[], None]]] = [(ft_period, self._poll_ft)]
        if self.robot_telemetry_fn is not None:
            tasks.append((1.0 / self.robot_rate_hz, self._poll_robot))
        if self.live.jpeg_rate_hz > 0:
            tasks.append((1.0 / self.live.jpeg_rate_hz, self._send_image))
        tasks.append((1.0 / self.live.cf_map_rate_hz, self._send_cf_map))
        tasks.append((1.0 / self.health_rate_hz, self._send_health))
        due = [self._clock.monotonic()] * len(tasks)
        while not self._stop.is_set():
            now = self._clock.monotonic()
            for k, (period, task) in enumerate(tasks):
                if now >= due[k]:
                    due[k] = max(due[k] + period, now)  # no burst after a stall
                    task()
            self._clock.wait(self._stop, max(0.0, min(due) - self._clock.monotonic()))

    def _poll_ft(self) -> None:
        if self.ft_sensor is None:
            return
        try:
            samples = self.ft_sensor.read()
        except Exception as exc:
            self._error("ft_sensor", exc)
            self._set_alarm("device", "ft_sensor", True, f"F/T sensor failed: {exc}")
            self._clock.wait(self._stop, self.retry_s)
            return
        self._set_alarm("device", "ft_sensor", False, "F/T sensor ok")
        if not samples:
            return
        self.ft_samples += len(samples)
        tared = self.tare.feed(samples, self._clock.time())
        last, bias = tared[-1]
        self.hub.publish(msg.ft_message(last, bias, self.tare.state().tared_unix_s))
        trial = self._recording
        if trial is not None and self.recorder is not None:
            try:
                for sample, used in tared:
                    self.recorder.add_resultant(trial, msg.resultant_row(sample, used))
            except Exception as exc:
                self._error("recorder", exc)

    def set_tare_alarm(self, active: bool, message: str) -> None:
        self._set_alarm("ft_tare", None, active, message)

    def contact_for_tare(self, max_age_s: float) -> str:
        """Why the wire may be loading the sensor now ("" when the newest analysed frame, at
        most max_age_s old, shows no contact): a tare must see the sensor unloaded."""
        result, published = self.latest_result, self.last_published_s
        if result is None or published is None:
            return "no analysed frame yet, so whether the wire touches the wall is unknown"
        age = self._clock.monotonic() - published
        if age > max_age_s:
            return (f"the newest analysed frame is {age:.1f} s old, so whether the wire touches "
                    "the wall is unknown")
        if result.contacts:
            forces = [c.get("f_N") for c in result.contacts]
            finite = [f for f in forces if isinstance(f, float) and math.isfinite(f)]
            peak = f" (max CF {max(finite):.3f} N)" if finite else ""
            return (f"the live estimate shows {len(result.contacts)} wall contact"
                    f"{'s' if len(result.contacts) != 1 else ''}{peak}")
        return ""

    def _poll_robot(self) -> None:
        assert self.robot_telemetry_fn is not None
        try:
            telemetry = self.robot_telemetry_fn()
        except Exception as exc:
            self._error("robot", exc)
            self._set_alarm("device", "robot", True, f"robot failed: {exc}")
            self._clock.wait(self._stop, self.retry_s)
            return
        self._set_alarm("device", "robot", False, "robot ok")
        flags: dict[str, Any] = {}
        if self.robot_flags_fn is not None:
            try:
                flags = self.robot_flags_fn()
            except Exception as exc:
                self._error("robot_flags", exc)
        self.hub.publish(msg.robot_message(telemetry, flags))
        trial = self._recording
        fresh = telemetry.t_s != self._last_robot_t_s  # a device not updated since: no new row
        self._last_robot_t_s = telemetry.t_s
        if trial is not None and self.recorder is not None and fresh:
            try:
                self.recorder.add_robot(trial, msg.robot_row(telemetry))
            except Exception as exc:
                self._error("recorder", exc)

    def _send_image(self) -> None:
        """The live view's image, to the clients and, while a trial records, to its replay."""
        last = self._last_image
        view = self._view
        trial = self._recording
        recording = trial is not None and self.recorder is not None
        if last is None or (self.hub.clients == 0 and not recording):
            return
        scale, origin = self._mm_per_px, (0.0, 0.0)
        if scale is None and view is not None:
            scale, origin = view.mm_per_px, view.origin_mm
        try:
            envelope = self.hub.publish(msg.image_message(
                last[0], last[1], width_px=self.live.jpeg_width_px,
                quality=self.live.jpeg_quality, mm_per_px=scale or (1.0, 1.0), origin_mm=origin))
        except Exception as exc:
            self._error("image", exc)
            return
        if recording and last[0] != self._last_recorded_image:
            assert trial is not None and self.recorder is not None
            try:
                self.recorder.add_image(trial, last[0], envelope.text)
                self._last_recorded_image = last[0]
            except Exception as exc:
                self._error("recorder", exc)

    def _send_cf_map(self) -> None:
        with self._map_lock:
            if self._cf_map is None:
                return
            points, forces = self._cf_map.snapshot()
            maximum = self._cf_map.maximum()
        self.hub.publish(msg.cf_map_message(points, forces, maximum))

    def _send_health(self) -> None:
        try:
            health = self.health()
            self._storage_alarm(health.get("recorder"))
            self.hub.publish({"type": "health", **_json_safe(health)})
        except Exception as exc:
            self._error("health", exc)

    def _storage_alarm(self, recorder: dict[str, Any] | None) -> None:
        """The storage alarm: on while commits fail (rows wait in the bounded queue) or
        while rows are being dropped by its bound."""
        if not recorder or "pending" not in recorder:
            return
        dropped = sum((recorder.get("dropped") or {}).values())
        dropping = dropped > self._dropped_seen
        self._dropped_seen = dropped
        failing = not recorder.get("ok", True)
        if failing or dropping:
            what = (f"{dropped} rows dropped (queue bound {recorder.get('max_pending_rows')})"
                    if dropped else f"{recorder['pending']} rows queued")
            self._set_alarm("storage", None, True,
                            f"storage: the database fails ({recorder.get('last_error')}); "
                            f"{what}")
        else:
            self._set_alarm("storage", None, False, "storage ok")


def _json_safe(value: Any) -> Any:
    """NaN/inf -> None, numpy scalars -> Python, recursively (health dicts)."""
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return plain(value)

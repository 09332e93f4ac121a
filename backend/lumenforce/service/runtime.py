"""The Runtime of `lumenforce serve`: config -> database (store + recorder) -> devices (the
digital twin only when a device is simulated) -> FrameAnalyzer -> LiveLoop + Hub, and the jog
controller.

Where the analysis starts from: with the twin's camera, its empty vessel, scale and base point
fill what the config leaves out and the walls are the phantom's; with a real camera the config
gives [calibration], [base] and [guidewire], the roadmap is `[segmentation] roadmap`
("first_frame": the camera's first frame; POST /api/config/roadmap recaptures it from the live
camera) and the walls are the roadmap's segmented vessel boundary.

`Runtime(config)` only reads or makes the tokens; `start()` opens everything (migrating the
database and marking trials left recording by a crash as interrupted) and `close()` shuts it
down in reverse order. Configuration changes from the API (calibration, guidewire,
segmentation, roadmap, CF limit) are validated by building the new analyzer before the loop
gets it, so a bad value is refused and the running analysis is never left broken. Nothing is
printed here: `lumenforce serve` shows the URL and tokens.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from pydantic import ValidationError
from sqlalchemy import Engine

from lumenforce.analysis.config import (
    BaseConfig,
    CalibrationConfig,
    GuidewireConfig,
    ModelConfig,
    SegmentationConfig,
    TrialConfigError,
    describe_validation_error,
)
from lumenforce.analysis.pipeline import FrameAnalyzer, build_analyzer
from lumenforce.analysis.video import read_image_gray
from lumenforce.core import limits
from lumenforce.core.calibration import Calibration
from lumenforce.core.fem.kernels import warm_up
from lumenforce.devices.protocols import Camera, DeviceError, DeviceStatus, ForceSensor, Robot
from lumenforce.errors import FieldError, LumenForceError
from lumenforce.io.calibration_json import (
    calibrate_images,
    decode_gray,
    load_calibration,
    parse_calibration,
    save_calibration,
)
from lumenforce.io.profile_csv import CsvFormatError, read_ei_profile_csv
from lumenforce.service.auth import Role, Tokens
from lumenforce.service.config import RigConfig, SafetyConfig
from lumenforce.service.hub import Hub
from lumenforce.service.instance_lock import DataDirLock
from lumenforce.service.jog import JogController
from lumenforce.service.live_analysis import start_fork_server
from lumenforce.service.loop import LiveLoop
from lumenforce.service.messages import hello_message, walls_message
from lumenforce.service.rig_devices import RigDevices, build_devices
from lumenforce.service.rig_file import write_settings
from lumenforce.service.setup_uploads import (
    bytes_writer,
    frame_size_problem,
    keep_upload,
    upload_path,
)
from lumenforce.service.storage.db import open_database
from lumenforce.service.storage.errors import StorageError
from lumenforce.service.storage.recorder import Recorder
from lumenforce.service.storage.store import TrialInfo, TrialStore
from lumenforce.service.twin_rig import make_twin, twin_trial_config
from lumenforce.service.watchdog import MonitorWatchdog
from lumenforce.sim.twin import DigitalTwin

READ_ONLY_SEGMENTATION_KEYS = ("roadmap",)
FIRST_FRAME_TIMEOUT_S = 10.0  # start-up waits this long for a real camera's first frame
RECAPTURE_TIMEOUT_S = 3.0  # a recapture waits this long for a frame taken after the request


class RuntimeStateError(LumenForceError, RuntimeError):
    """An operation the service cannot do in its present state (not started, no frame)."""


class RuntimeSetupError(LumenForceError):
    """The rig cannot be brought up as configured (the message names the key)."""


@dataclass(frozen=True)
class AnalysisSettings:
    """What the analyzer is built from; `*_source` say where each came from ("config",
    "twin", "camera", "api" or the roadmap's file)."""

    calibration: CalibrationConfig
    base_px: tuple[float, float]
    guidewire: GuidewireConfig
    segmentation: SegmentationConfig
    model: ModelConfig
    roadmap: np.ndarray
    calibration_source: str
    guidewire_source: str
    roadmap_source: str
    roadmap_unix_s: float

    def analyzer(self) -> FrameAnalyzer:
        """A fresh FrameAnalyzer of these settings (raises for unusable ones)."""
        return build_analyzer(self.roadmap, self.calibration, self.base_px, self.guidewire,
                              self.segmentation, self.model)


class _Factory:
    """analyzer_factory for the loop: the analyzer already built (to validate the settings)
    first, fresh ones of the same settings when the loop asks again. Pickled (for the
    analysis process) it carries the built analyzer while it is unused here: unpickling it
    takes milliseconds where building it again (the roadmap's segmentation) takes seconds."""

    def __init__(self, settings: AnalysisSettings, built: FrameAnalyzer | None) -> None:
        self.settings = settings
        self._built = built

    def __call__(self) -> FrameAnalyzer:
        built, self._built = self._built, None
        return built if built is not None else self.settings.analyzer()



def _factory(settings: AnalysisSettings, built: FrameAnalyzer) -> Callable[[], FrameAnalyzer]:
    return _Factory(settings, built)


Section = TypeVar("Section")
R = TypeVar("R")


def _required(key: str, value: Section | None, driver: str, what: str) -> Section:
    """A rig config section the analysis cannot do without (RuntimeSetupError naming it)."""
    if value is None:
        raise RuntimeSetupError(f"[{key}]: required with camera.driver = {driver!r} "
                                f"(give {what})")
    return value


def _section_error(section: str, exc: ValidationError) -> TrialConfigError:
    key, reason = describe_validation_error(exc)
    return TrialConfigError(section, key, reason)


class Runtime:
    """Everything `lumenforce serve` runs, on one RigConfig (see the module docstring)."""

    def __init__(self, config: RigConfig) -> None:
        self.config = config
        self.data_dir = config.server.data_dir
        self.max_upload_bytes = config.server.max_upload_bytes
        self.hub = Hub()
        self.interrupted: list[int] = []
        self.data_dir_lock = DataDirLock(self.data_dir)
        self._tokens: Tokens | None = None
        # configuration changes one at a time, and trial start/stop one at a time; neither is
        # ever taken by the robot's safety routes (e-stop, stop, deadman, monitor)
        self._config_lock = threading.Lock()
        self._trial_lock = threading.Lock()
        self._untared_trial: int | None = None  # started without a tare: its ft_tare alarm
        self.config_path: Path | None = None  # the RIG.toml it was started with (serve sets it)
        self._safety = config.safety
        self._engine: Engine | None = None
        self._store: TrialStore | None = None
        self._recorder: Recorder | None = None
        self._twin: DigitalTwin | None = None
        self._devices: RigDevices | None = None
        self._jog: JogController | None = None
        self._loop: LiveLoop | None = None
        self._monitor: MonitorWatchdog | None = None
        self._settings: AnalysisSettings | None = None
        self._walls_mm: list[np.ndarray] = []
        self._roadmap_wire_px = 0  # wire pixels the analyzer found in the roadmap in use

    # -- life cycle -------------------------------------------------------------------------
    def start(self) -> None:
        """Open the database (migrated to head; interrupted trials marked), the devices, the
        jog controller and the live loop."""
        if self._engine is not None:
            raise RuntimeStateError("the service is already started")
        try:
            self.lock_data_dir()  # before anything in the folder is touched
            if not self._phantom_camera:
                self._camera_sections()  # refused before any device is opened
            self._tokens = Tokens.load(self.config.auth, self.data_dir)
            self._engine = open_database(self.config.database_url(), self.config.server.rig_name)
            self._store = TrialStore(self._engine, self.config.server.rig_name)
            self.interrupted = self._store.mark_interrupted()
            self._recorder = Recorder(self._engine)
            if self.config.live.analysis == "process":
                start_fork_server()  # its imports run beside the twin's and the devices'
            if self.config.uses_twin:
                self._twin = make_twin(self.config)
                self._twin.start()
            try:
                self._devices = build_devices(self.config, self._twin)
            except DeviceError as exc:
                raise RuntimeSetupError(str(exc)) from exc
            robot = self._devices.robot
            self._jog = JogController(robot, robot.limits, self._safety.cf_limit_N,
                                      self._safety.stop_on_limit,
                                      stop_on=self._safety.stop_on)
            self._settings = self._initial_settings()
            analyzer = self._settings.analyzer()
            self._roadmap_wire_px = int(np.count_nonzero(analyzer.roadmap_wire))
            self._walls_mm = self._walls_of(analyzer)
            self._loop = self._make_loop(analyzer)
            loop = self._loop
            self._monitor = MonitorWatchdog(lambda: loop.last_published_s, loop.stage,
                                            self._jog, loop.set_monitor_alarm,
                                            self._safety.monitor_timeout_s)
            self._monitor.start()
            if self.config.live.analysis == "thread":
                # the solver's compiled kernels, from their disk cache or the compiler, while
                # the camera delivers its first frames (a first compile takes seconds); the
                # analysis process loads them itself
                threading.Thread(target=warm_up, name="lumenforce-warm-up",
                                 daemon=True).start()
            self._loop.start()
        except BaseException:
            self.close()
            raise

    def _make_loop(self, analyzer: FrameAnalyzer) -> LiveLoop:
        jog, recorder = self.jog, self.recorder
        camera = self.camera
        return LiveLoop(camera, _factory(self.settings, analyzer), self.hub, recorder,
                        self.robot.telemetry, self.ft_sensor, config=self.config,
                        cf_limit_N=self._safety.cf_limit_N, on_cf_interval=jog.on_cf,
                        frame_unix_s=camera.captured_unix_s,
                        robot_flags=self._robot_flags,
                        wall_mm=self._walls_mm if self._phantom_camera else None,
                        on_device_error=self._on_device_error)

    @property
    def _phantom_camera(self) -> bool:
        """Whether the frames are the twin's (its phantom model gives walls and defaults)."""
        return self.config.camera.driver == "simulated"

    def _walls_of(self, analyzer: FrameAnalyzer) -> list[np.ndarray]:
        """The walls drawn and mapped: the twin's phantom walls with its camera, else the
        roadmap's segmented vessel boundary."""
        if self._phantom_camera:
            return self.twin.wall_polylines_mm()
        return analyzer.wall_polylines_mm()

    def _on_device_error(self, device: str, message: str | None) -> None:
        """A device failed (message) or recovered (None): a failure stops the robot."""
        if message is not None and self._jog is not None:
            self._jog.stop()

    def close(self) -> None:
        """Stop the loop, the robot (jog controller), the twin, then commit and close the
        database; safe to call twice or after a failed start."""
        monitor, self._monitor = self._monitor, None
        loop, self._loop = self._loop, None
        jog, self._jog = self._jog, None
        devices, self._devices = self._devices, None
        twin, self._twin = self._twin, None
        recorder, self._recorder = self._recorder, None
        engine, self._engine = self._engine, None
        self._store = None
        try:
            for closer in (monitor, loop, jog, devices, twin, recorder):
                if closer is not None:
                    closer.close()
            if engine is not None:
                engine.dispose()
        finally:
            self.data_dir_lock.release()

    def lock_data_dir(self) -> None:
        """Take data_dir for this process (DataDirInUse naming the holder); start() does it
        first, `lumenforce serve` before it binds its port."""
        self.data_dir_lock.acquire(self.config.server.host, self.config.server.port)

    @property
    def tokens(self) -> Tokens:
        """The role tokens (loaded by start(), once the data folder is ours)."""
        tokens: Tokens = self._require(self._tokens)
        return tokens

    @property
    def started(self) -> bool:
        return self._engine is not None

    @staticmethod
    def _require(value: Any) -> Any:
        if value is None:
            raise RuntimeStateError("the service is not started (or already closed)")
        return value

    @property
    def store(self) -> TrialStore:
        store: TrialStore = self._require(self._store)
        return store

    @property
    def recorder(self) -> Recorder:
        recorder: Recorder = self._require(self._recorder)
        return recorder

    @property
    def jog(self) -> JogController:
        jog: JogController = self._require(self._jog)
        return jog

    @property
    def loop(self) -> LiveLoop:
        loop: LiveLoop = self._require(self._loop)
        return loop

    @property
    def twin(self) -> DigitalTwin:
        """The digital twin (RuntimeStateError when every device is real: none runs)."""
        if self._twin is None and self.started:
            raise RuntimeStateError("no digital twin runs: every device of this rig is real")
        twin: DigitalTwin = self._require(self._twin)
        return twin

    @property
    def devices(self) -> RigDevices:
        devices: RigDevices = self._require(self._devices)
        return devices

    @property
    def camera(self) -> Camera:
        return self.devices.camera

    @property
    def robot(self) -> Robot:
        return self.devices.robot

    @property
    def ft_sensor(self) -> ForceSensor:
        return self.devices.ft_sensor

    @property
    def settings(self) -> AnalysisSettings:
        settings: AnalysisSettings = self._require(self._settings)
        return settings

    # -- state for the API -------------------------------------------------------------------
    def _robot_flags(self) -> dict[str, Any]:
        state = self.jog.state()
        return {"jog_active": state.jog_active, "estop": state.estop,
                "insert_blocked": state.insert_blocked}

    def robot_state(self) -> dict[str, Any]:
        """Measured telemetry and the jog pad's flags (GET /api/robot)."""
        telemetry = self.robot.telemetry()
        jog = self.jog.state()
        message = "; ".join(m for m in (jog.message, telemetry.message) if m)
        return {"t_s": telemetry.t_s, "insertion_mm": telemetry.insertion_mm,
                "rotation_deg": telemetry.rotation_deg,
                "insertion_mm_s": telemetry.insertion_mm_s,
                "rotation_deg_s": telemetry.rotation_deg_s, "state": telemetry.state,
                "message": message, "jog_active": jog.jog_active, "estop": jog.estop,
                "insert_blocked": jog.insert_blocked, "last_cf_N": jog.last_cf_N}

    def health(self) -> dict[str, Any]:
        """Devices, loop statistics, recorder backlog, clients, recording trial."""
        statuses: list[DeviceStatus] = []
        for device in (self.camera, self.robot, self.ft_sensor):
            try:
                statuses.append(device.status())
            except LumenForceError as exc:
                statuses.append(DeviceStatus(type(device).__name__, "real", False, str(exc)))
        loop = self.loop.stats()
        recorder = self.recorder.health()
        alarms = self.loop.alarms()
        monitor = self._require(self._monitor).state
        ok = (all(s.ok for s in statuses) and bool(loop.get("running", True))
              and bool(recorder.get("ok", True)) and monitor.ok
              and not any(a["active"] and a["kind"] not in ("cf_limit", "ft_tare")
                          for a in alarms))
        return {"status": "ok" if ok else "degraded",
                "monitor": {"ok": monitor.ok, "frame_age_s": monitor.frame_age_s,
                            "stage": monitor.stage, "message": monitor.message,
                            "timeout_s": self._safety.monitor_timeout_s},
                "devices": [{"name": s.name, "kind": s.kind, "ok": s.ok, "message": s.message}
                            for s in statuses],
                "loop": loop, "recorder": recorder, "alarms": alarms,
                "clients": self.hub.clients,
                "recording_trial": self.loop.recording_trial_id,
                "interrupted_at_start": self.interrupted}

    def dashboard_url(self, role: Role = Role.operator) -> str:
        """The dashboard's URL with the role's token (what `lumenforce serve` prints); a
        wildcard bind address is shown as 127.0.0.1."""
        host = self.config.server.host
        host = "127.0.0.1" if host in ("", "0.0.0.0", "::") else host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.config.server.port}/?token={self.tokens.token(role)}"

    def hello(self, role: str) -> dict[str, Any]:
        """The first websocket message for a client of `role`."""
        return hello_message(role, self._walls_mm, self._safety.cf_limit_N)

    # -- trials ------------------------------------------------------------------------------
    def start_trial(self, trial_id: int) -> TrialInfo:
        """Start recording: the trial's state first (only one records), then (with
        [ft_sensor] tare_on_start) the F/T tare, then the loop's rows go to it and the wall
        CF map starts afresh. A tare the live estimate forbids (contact, or no fresh frame) or
        that gets no samples is skipped with an ft_tare alarm: the trial records with the
        previous bias, which resultant.csv names."""
        with self._trial_lock:
            info = self.store.start_trial(trial_id, self.config_snapshot())
            if self.config.ft_sensor.tare_on_start and self.loop.ft_sensor is not None:
                try:
                    self.tare_ft()
                except (RuntimeStateError, DeviceError) as exc:
                    self.loop.set_tare_alarm(True, f"trial {trial_id} started without a tare: "
                                                   f"{exc}")
                    self._untared_trial = trial_id  # its alarm ends with it
            self.loop.start_recording(trial_id)
            return info

    def config_snapshot(self) -> dict[str, Any]:
        """The settings a trial starting now is recorded with (kept with it for its archive):
        the rig's configuration without its tokens, the analysis's settings and where each
        came from, the safety limits and the F/T tare."""
        settings = self._require(self._settings)
        return {
            "rig_name": self.config.server.rig_name,
            "rig": self.config.model_dump(mode="json", exclude={"auth"}),
            "analysis": {
                "calibration": settings.calibration.model_dump(mode="json"),
                "calibration_source": settings.calibration_source,
                "base_px": list(settings.base_px),
                "guidewire": settings.guidewire.model_dump(mode="json"),
                "guidewire_source": settings.guidewire_source,
                "segmentation": settings.segmentation.model_dump(mode="json"),
                "model": settings.model.model_dump(mode="json"),
                "roadmap_source": settings.roadmap_source,
                "roadmap_unix_s": settings.roadmap_unix_s,
            },
            "safety": self._safety.model_dump(mode="json"),
            "ft_tare": self.loop.tare.state().as_dict(),
            "walls_mm": [np.round(np.asarray(w, dtype=float), 3).tolist()
                         for w in self._walls_mm],
        }

    def tare_ft(self, duration_s: float | None = None, force: bool = False) -> dict[str, Any]:
        """Tare the F/T sensor: average it for duration_s ([ft_sensor] tare_s by default) and
        subtract that from then on. Refused (RuntimeStateError) while the live estimate shows
        the wire touching the wall or cannot tell, unless force (then the answer's warning
        says why it may be loaded); DeviceError when no samples come."""
        if self.loop.ft_sensor is None:
            raise RuntimeStateError("no F/T sensor: there is nothing to tare")
        duration = float(self.config.ft_sensor.tare_s if duration_s is None else duration_s)
        if not (math.isfinite(duration) and limits.TARE_S.contains(duration)):
            raise FieldError("duration_s", f"{duration!r} s: must be in "
                                           f"{limits.TARE_S.describe()}")
        problem = self.loop.contact_for_tare(self.config.safety.monitor_timeout_s)
        if problem and not force:
            raise RuntimeStateError(f"tare refused: {problem}; a tare must see the sensor "
                                    "unloaded (retract the wire, or tare with force=true)")
        request = self.loop.tare.begin(duration)
        wait_s = duration + max(1.0, 10.0 / self.loop.ft_sensor.rate_hz)
        if not request.done.wait(wait_s):
            self.loop.tare.cancel(request, f"no F/T samples for {wait_s:.1f} s")
        if request.bias is None:
            self.loop.set_tare_alarm(True, f"tare failed: {request.error}; the previous bias "
                                           "stays")
            raise DeviceError(f"ft_sensor: tare failed: {request.error}")
        self.loop.set_tare_alarm(False, "F/T tared")
        warning = f"tared although {problem}: the bias may include a load" if problem else ""
        return {**self.loop.tare.state().as_dict(), "warning": warning}

    def stop_trial(self, trial_id: int) -> TrialInfo:
        """Stop recording: the loop stops sending rows, the recorder commits what it holds,
        then the trial is marked stopped. When the database fails meanwhile, the loop stays
        stopped and the stop is queued behind the trial's rows: the recorder commits both
        once the database works again (StorageError says so); nothing is lost and the
        database never says "stopped" before the rows are in."""
        with self._trial_lock:
            if self._untared_trial == trial_id:
                self._untared_trial = None
                self.loop.set_tare_alarm(False, f"trial {trial_id} stopped")
            if self.loop.recording_trial_id == trial_id:
                self.loop.stop_recording()
                try:
                    self.recorder.flush()
                    return self.store.stop_trial(trial_id)
                except StorageError as exc:
                    self.recorder.stop_trial_when_committed(trial_id)
                    pending = self.recorder.health()["pending"]
                    raise StorageError(
                        f"trial {trial_id}: recording stopped, but the database failed ({exc}); "
                        f"its {pending} queued rows and the stop are kept and committed when "
                        "the database works again") from None
            return self.store.stop_trial(trial_id)

    # -- configuration -----------------------------------------------------------------------
    def _initial_settings(self) -> AnalysisSettings:
        cfg = self.config
        if self._phantom_camera:  # the twin's scale, base point and wire fill the gaps
            defaults = twin_trial_config(cfg, self.twin)
            calibration, base, guidewire = defaults.calibration, defaults.base, \
                defaults.guidewire
            segmentation = defaults.segmentation
        else:
            calibration, base, guidewire = self._camera_sections()
            segmentation = cfg.segmentation
        roadmap_path = cfg.segmentation.roadmap
        if roadmap_path != "first_frame":
            roadmap, roadmap_source = read_image_gray(Path(roadmap_path), "roadmap"), \
                str(roadmap_path)
        elif self._phantom_camera:
            roadmap, roadmap_source = self.twin.roadmap(), "twin"
        else:
            roadmap, roadmap_source = self._first_camera_frame(), "camera"
        point = base.point_px
        return AnalysisSettings(
            calibration=calibration, base_px=(float(point[0]), float(point[1])),
            guidewire=guidewire, segmentation=segmentation, model=cfg.model, roadmap=roadmap,
            calibration_source="config" if cfg.calibration else "twin",
            guidewire_source="config" if cfg.guidewire else "twin",
            roadmap_source=roadmap_source, roadmap_unix_s=time.time())

    def _camera_sections(self) -> tuple[CalibrationConfig, BaseConfig, GuidewireConfig]:
        """A real camera's [calibration], [base] and [guidewire]: nothing of the twin's phantom
        fits its frames, so the config must give them (RuntimeSetupError naming the first
        missing)."""
        cfg, driver = self.config, self.config.camera.driver
        return (_required("calibration", cfg.calibration, driver, "mm_per_px or a homography"),
                _required("base", cfg.base, driver, "point_px, the pixel where the wire starts"),
                _required("guidewire", cfg.guidewire, driver,
                          "the wire's profile and diameter_mm"))

    def _first_camera_frame(self) -> np.ndarray:
        """The camera's first frame (the loop is not running yet), for roadmap = first_frame."""
        camera = self.camera
        if camera.wait_frame(FIRST_FRAME_TIMEOUT_S):
            frame = camera.grab()
            if frame is not None:
                return frame.image
        status = camera.status()
        raise RuntimeSetupError(
            f"camera: no frame within {FIRST_FRAME_TIMEOUT_S:g} s for [segmentation] roadmap = "
            f"\"first_frame\" ({status.message or 'no reason given'}); check camera.source or "
            "give an empty-vessel image as roadmap")

    def _apply(self, settings: AnalysisSettings) -> FrameAnalyzer:
        """Build the analyzer of `settings` (raising for unusable ones) and hand it over;
        callers hold _config_lock from reading the present settings to here."""
        analyzer = settings.analyzer()
        self.loop.set_analyzer_factory(_factory(settings, analyzer))
        self._settings = settings
        self._roadmap_wire_px = int(np.count_nonzero(analyzer.roadmap_wire))
        return analyzer

    def calibration_info(self) -> dict[str, Any]:
        s = self.settings
        cal = s.calibration
        return {"kind": cal.kind, "mm_per_px": cal.mm_per_px, "homography": cal.homography,
                "file": str(cal.file) if cal.file else None,
                "mm_per_px_nominal": cal.to_calibration().mm_per_px_nominal,
                "source": s.calibration_source}

    def set_calibration(self, data: dict[str, Any]) -> None:
        """A scale or homography calibration (422 for a bad one, e.g. a singular matrix)."""
        try:
            cal = CalibrationConfig.model_validate(data, context={"base_dir": self.data_dir})
        except ValidationError as exc:
            raise _section_error("calibration", exc) from None
        with self._config_lock:
            self._apply(replace(self.settings, calibration=cal, calibration_source="api"))

    def guidewire_info(self) -> dict[str, Any]:
        s = self.settings
        gw = s.guidewire
        return {"profile": gw.csv_path.name if gw.csv_path else gw.profile,
                "diameter_mm": gw.diameter_mm, "csv": gw.csv_path is not None,
                "ei_profile": [list(map(float, r)) for r in gw.case_fields()["ei_profile"]],
                "ei_tolerance": gw.tolerance, "source": s.guidewire_source}

    def _set_guidewire(self, profile: str, diameter_mm: float | None, source: str
                       ) -> dict[str, Any]:
        d = self.settings.guidewire.diameter_mm if diameter_mm is None else float(diameter_mm)
        try:
            gw = GuidewireConfig.model_validate({"profile": profile, "diameter_mm": d,
                                                 "ei_tolerance":
                                                     self.settings.guidewire.ei_tolerance},
                                                context={"base_dir": self.data_dir})
        except ValidationError as exc:
            raise _section_error("guidewire", exc) from None
        with self._config_lock:
            self._apply(replace(self.settings, guidewire=gw, guidewire_source=source))
        return self.guidewire_info()

    def set_builtin_guidewire(self, profile: str, diameter_mm: float | None) -> dict[str, Any]:
        """A built-in profile by name (PROFILES/ALIASES)."""
        return self._set_guidewire(profile, diameter_mm, "api")

    def set_guidewire_csv(self, data: bytes, diameter_mm: float | None,
                          name: str | None = None) -> dict[str, Any]:
        """An uploaded EI profile CSV: checked by the io.profile_csv reader (CsvFormatError
        naming the line and column), kept in data_dir/guidewires/, then used."""
        path = upload_path(self.data_dir / "guidewires", name, "uploaded", ".csv")

        def check(tmp: Path) -> None:
            try:
                read_ei_profile_csv(tmp)
            except CsvFormatError as exc:
                raise CsvFormatError("EI CSV upload", exc.line, exc.column, exc.reason) from None

        keep_upload(path, bytes_writer(data), check, "EI CSV upload")
        return self._use_upload(path, lambda: self._set_guidewire(str(path), diameter_mm, "api"))

    def _use_upload(self, path: Path, use: Callable[[], R]) -> R:
        """use() a kept upload; if it is refused (e.g. the analyzer cannot be built with it)
        the file goes again."""
        try:
            return use()
        except BaseException:
            path.unlink(missing_ok=True)
            raise

    def set_calibration_file(self, data: bytes, name: str | None = None) -> dict[str, Any]:
        """An uploaded calibration JSON (the format `lumenforce calibrate` writes), checked by
        the same reader as [calibration] file, kept in data_dir/calibrations/, then used."""
        label = f"calibration upload {name or ''}".strip()
        path = upload_path(self.data_dir / "calibrations", name, "calibration", ".json")

        def check(tmp: Path) -> None:
            self._check_calibration_size(parse_calibration(tmp.read_text(encoding="utf-8",
                                                                         errors="replace"),
                                                           label), label)

        keep_upload(path, bytes_writer(data), check, label)
        return self._use_upload(path, lambda: self._use_calibration_file(path))

    def calibrate_checkerboard(self, images: list[tuple[str, bytes]], board: str,
                               square_mm: float) -> dict[str, Any]:
        """Calibrate from uploaded checkerboard images with the code of `lumenforce calibrate`
        (the first image's board is the phantom plane), keep the result in
        data_dir/calibrations/ and use it; the answer adds the reprojection RMS and notes."""
        names = [name or f"image {i + 1}" for i, (name, _) in enumerate(images)]
        decoded = [decode_gray(data, n) for n, (_, data) in zip(names, images, strict=True)]
        for n, img in zip(names, decoded, strict=True):
            problem = frame_size_problem(img.shape[1], img.shape[0], self.settings.roadmap)
            if problem:
                raise TrialConfigError(n, None, problem)
        result = calibrate_images(decoded, names, board, square_mm)
        path = upload_path(self.data_dir / "calibrations", None, "checkerboard", ".json")
        keep_upload(path, lambda tmp: save_calibration(tmp, result), load_calibration,
                    "checkerboard calibration")
        info = self._use_upload(path, lambda: self._use_calibration_file(path))
        return {**info, "rms_px": result.rms_px, "plane_rms_mm": result.plane_rms_mm,
                "images": len(decoded),
                "board": list(result.board), "square_mm": result.square_mm,
                "lens_model": result.calibration.camera_matrix is not None,
                "notes": list(result.notes)}

    def _check_calibration_size(self, cal: Calibration, label: str) -> None:
        if cal.image_size is not None:
            problem = frame_size_problem(*cal.image_size, self.settings.roadmap)
            if problem:
                raise TrialConfigError(label, "image_size", problem)

    def _use_calibration_file(self, path: Path) -> dict[str, Any]:
        self.set_calibration({"file": str(path)})
        return self.calibration_info()

    def segmentation_info(self) -> dict[str, Any]:
        return self.settings.segmentation.model_dump(mode="json")

    def set_segmentation(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Replace the given [segmentation] keys (unknown or read-only keys: 422)."""
        known = set(SegmentationConfig.model_fields) - set(READ_ONLY_SEGMENTATION_KEYS)
        for key in changes:
            if key in READ_ONLY_SEGMENTATION_KEYS:
                raise TrialConfigError("segmentation", key, "cannot be set here: POST "
                                       "/api/config/roadmap recaptures the roadmap")
            if key not in known:
                raise TrialConfigError("segmentation", key,
                                       f"unknown key; known: {', '.join(sorted(known))}")
        with self._config_lock:
            current = self.settings.segmentation
            merged = {**current.model_dump(), **changes}
            try:
                seg = SegmentationConfig.model_validate(merged,
                                                        context={"base_dir": self.data_dir})
            except ValidationError as exc:
                raise _section_error("segmentation", exc) from None
            self._apply(replace(self.settings, segmentation=seg))
        return self.segmentation_info()

    def recapture_roadmap(self) -> dict[str, Any]:
        """A new roadmap from the live camera (the twin's empty vessel with the twin's camera;
        else the first frame taken after the request: the vessel must be empty then); the
        walls follow it and clients get them in a "walls" message."""
        if self._phantom_camera:
            return self._use_roadmap(self.twin.roadmap(), "twin")
        return self._use_roadmap(self._live_camera_frame(), "camera")

    def upload_roadmap(self, data: bytes, name: str | None = None) -> dict[str, Any]:
        """An uploaded empty-vessel image (any format OpenCV reads, the camera's frame size),
        read as [segmentation] roadmap is, kept in data_dir/roadmaps/ (so Write to RIG.toml
        can name it) and used; the walls follow it."""
        label = f"roadmap upload {name or ''}".strip()
        path = upload_path(self.data_dir / "roadmaps", name, "roadmap",
                           Path(name or "").suffix.lower()[:6] or ".png")

        def check(tmp: Path) -> np.ndarray:
            image = read_image_gray(tmp, label)
            problem = frame_size_problem(image.shape[1], image.shape[0], self.settings.roadmap)
            if problem:
                raise TrialConfigError(label, None, problem)
            return image

        roadmap = keep_upload(path, bytes_writer(data), check, label)
        return self._use_upload(path, lambda: self._use_roadmap(roadmap, str(path)))

    def _use_roadmap(self, roadmap: np.ndarray, source: str) -> dict[str, Any]:
        """Analyse from `roadmap` on; with a real camera the walls drawn become its segmented
        boundary (the twin's stay its phantom's)."""
        with self._config_lock:
            settings = replace(self.settings, roadmap=roadmap, roadmap_source=source,
                               roadmap_unix_s=time.time())
            analyzer = self._apply(settings)
            if not self._phantom_camera:
                self._walls_mm = self._walls_of(analyzer)
                self.hub.publish(walls_message(self._walls_mm))
            return self.roadmap_info()

    def roadmap_info(self) -> dict[str, Any]:
        """The roadmap in use: its size (px), when it was taken (unix s), the wire pixels
        seen in it, and where it came from ("twin", "camera" or its file)."""
        s = self.settings
        return {"width_px": int(s.roadmap.shape[1]), "height_px": int(s.roadmap.shape[0]),
                "captured_unix_s": s.roadmap_unix_s, "wire_px": self._roadmap_wire_px,
                "source": s.roadmap_source}

    def _live_camera_frame(self) -> np.ndarray:
        """The image of the first frame the loop receives after now (RuntimeStateError naming
        the camera's state when none comes within RECAPTURE_TIMEOUT_S)."""
        asked_unix_s = time.time()
        frame = self.loop.frame_after(asked_unix_s, RECAPTURE_TIMEOUT_S)
        if frame is None:
            status = self.camera.status()
            raise RuntimeStateError(
                f"no camera frame within {RECAPTURE_TIMEOUT_S:g} s to capture the roadmap "
                f"from ({status.message or 'camera ' + ('ok' if status.ok else 'not ok')})")
        return frame.image

    def persist_settings(self) -> dict[str, Any]:
        """Write the settings in use back into RIG.toml (the --config file; without one
        data_dir/RIG.toml, which the answer's note says): [safety], [segmentation], and
        [calibration] and [guidewire] when they were set here (not the twin's defaults)."""
        path = self.config_path or (self.data_dir / "RIG.toml")
        s = self.settings
        seg = {k: v for k, v in s.segmentation.model_dump(mode="json").items()
               if k not in READ_ONLY_SEGMENTATION_KEYS}
        if s.roadmap_source not in ("twin", "camera"):  # a file: the config's or an upload
            seg["roadmap"] = s.roadmap_source
        sections: dict[str, dict[str, Any]] = {
            "safety": {"cf_limit_N": self._safety.cf_limit_N,
                       "stop_on_limit": self._safety.stop_on_limit,
                       # the default is written as no key (an older file stays as it was)
                       "stop_on": (None if self._safety.stop_on == "estimate"
                                   else self._safety.stop_on)},
            "segmentation": seg}
        if s.calibration_source not in ("twin", "camera"):
            cal = s.calibration.model_dump(mode="json")
            sections["calibration"] = {k: cal.get(k) for k in ("mm_per_px", "homography", "file")}
        if s.guidewire_source != "twin":
            sections["guidewire"] = s.guidewire.model_dump(mode="json")
        written = write_settings(path, sections)
        note = ("" if self.config_path is not None else
                f"the service was started without --config: start it with --config {path} "
                "to use these settings")
        return {"path": str(path), "written": written, "note": note}

    def safety_info(self) -> dict[str, Any]:
        return {"cf_limit_N": self._safety.cf_limit_N,
                "stop_on_limit": self._safety.stop_on_limit,
                "stop_on": self._safety.stop_on}

    def set_safety(self, cf_limit_N: float, stop_on_limit: bool,
                   stop_on: str | None = None) -> None:
        """Change the CF limit (N) for the alarm and the insertion restraint at once, and
        what must pass it to stop insertion (stop_on "estimate" or "upper"; None: as is)."""
        try:
            safety = SafetyConfig.model_validate({
                **self._safety.model_dump(), "cf_limit_N": cf_limit_N,
                "stop_on_limit": stop_on_limit,
                "stop_on": self._safety.stop_on if stop_on is None else stop_on})
        except ValidationError as exc:
            raise _section_error("safety", exc) from None
        self.jog.set_safety(safety.cf_limit_N, safety.stop_on_limit, safety.stop_on)
        self.loop.set_cf_limit(safety.cf_limit_N)
        self._safety = safety

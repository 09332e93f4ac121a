"""Rig configuration (RIG.toml) of `lumenforce serve`: pydantic models and the loader.

Every section is optional: with no file at all the service runs on the digital twin. The trial
sections of TRIAL.toml ([calibration], [base], [guidewire], [segmentation], [model]) are
accepted as they are; missing ones get the twin's defaults when the camera is simulated.
Unknown keys are allowed. Environment variables override the file:
``LUMENFORCE_SERVER__PORT=9000`` sets [server] port. Every problem raises
:class:`RigConfigError` "FILE: dotted.key: reason".
"""

from __future__ import annotations

import os
import socket
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from lumenforce.analysis.config import (
    BaseConfig,
    CalibrationConfig,
    GuidewireConfig,
    ModelConfig,
    SegmentationConfig,
    TrialConfigError,
    describe_validation_error,
    read_toml,
)
from lumenforce.bounds import Within
from lumenforce.core import limits
from lumenforce.devices.protocols import RobotLimits

ENV_PREFIX = "LUMENFORCE_"
TARGETS = ("RCCA", "RSA", "LCCA", "LSA", "other")


class RigConfigError(TrialConfigError):
    """An unusable rig config; the message names the file and the dotted key."""


class _Section(BaseModel):
    model_config = ConfigDict(allow_inf_nan=False, extra="allow", frozen=True)


class ServerConfig(_Section):
    """Where the service listens and keeps its data. database_url: empty for SQLite in
    data_dir (WAL mode), else any SQLAlchemy URL (e.g. postgresql+psycopg://...). rig_name:
    the rig every trial it records belongs to (default the host name); rigs sharing one
    database record at the same time, one trial each."""

    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    data_dir: Path = Path("./lumenforce-data")
    database_url: str = ""
    # checkerboard images and roadmaps are camera frames: a few MB each
    max_upload_bytes: int = Field(default=50_000_000, gt=0, le=1_000_000_000)
    rig_name: str = Field(default_factory=lambda: socket.gethostname()[:100] or "rig",
                          min_length=1, max_length=100, pattern=r"^[A-Za-z0-9][A-Za-z0-9 ._-]*$")


class CameraConfig(_Section):
    """driver "simulated" (the twin's camera) or "opencv" with source: a device index, a
    video file or a stream URL. width/height: requested resolution (opencv)."""

    driver: Literal["simulated", "opencv"] = "simulated"
    source: int | str = 0
    fps: Annotated[float, Within(limits.CAMERA_FPS)] = 30.0
    width: int | None = Field(default=None, gt=0, le=20000)
    height: int | None = Field(default=None, gt=0, le=20000)


class RobotSection(_Section):
    """driver "simulated" or "dynamixel" (port, baudrate, the two servo IDs, the insertion
    wheel's diameter and the rotation gantry's ratio). Velocity and travel limits are enforced
    before anything is sent."""

    driver: Literal["simulated", "dynamixel"] = "simulated"
    port: str = "/dev/ttyUSB0"
    baudrate: int = Field(default=57600, gt=0)
    insertion_id: int = Field(default=1, ge=0, le=252)
    rotation_id: int = Field(default=2, ge=0, le=252)
    wheel_diameter_mm: float = Field(default=10.0, ge=1, le=200)
    gantry_ratio: float = Field(default=1.0, ge=0.01, le=100)
    # unset: the product's default (RobotLimits), lowered on real servos to what their
    # Velocity Limit allows; a value set here above that limit is refused before anything moves
    max_insertion_mm_s: Annotated[float | None, Within(limits.SPEED_MM_S),
                                  Field(gt=0)] = None
    max_rotation_deg_s: Annotated[float | None, Within(limits.ROTATION_DEG_S),
                                  Field(gt=0)] = None
    insertion_max_mm: Annotated[float, Within(limits.INSERTION_TRAVEL_MM)] = 400.0

    def unset_speeds(self) -> frozenset[str]:
        """The speed limits left to their defaults (derived from the servos on a real rig)."""
        return frozenset(name for name in ("max_insertion_mm_s", "max_rotation_deg_s")
                         if getattr(self, name) is None)

    def robot_limits(self) -> RobotLimits:
        """The configured limits, defaults where unset."""
        given = {name: getattr(self, name) for name in ("max_insertion_mm_s",
                                                        "max_rotation_deg_s")
                 if getattr(self, name) is not None}
        return RobotLimits(insertion_max_mm=self.insertion_max_mm, **given)


class FTSensorSection(_Section):
    """driver "simulated" or "nidaqmx" (device, the ATI calibration file, rate). tare_s: how
    long a tare averages the unloaded sensor; tare_on_start: tare when a trial starts (skipped,
    with an alarm, when the live estimate shows the wire touching the wall)."""

    driver: Literal["simulated", "nidaqmx"] = "simulated"
    device: str = "Dev1"
    calibration_file: Path | None = None
    calibration_index: int = Field(default=1, ge=1, le=64)  # which <Calibration> of the .cal
    rate_hz: float = Field(default=60.0, gt=0, le=1000)
    tare_s: Annotated[float, Within(limits.TARE_S)] = 1.0
    tare_on_start: bool = True


class SimulationConfig(_Section):
    """The digital twin: phantom, wire-wall friction, wire profile and camera scale."""

    phantom: str = "aortic-arch"
    mu: Annotated[float, Within(limits.FRICTION_MU)] = 0.05
    profile: str = "stiff-035"
    mm_per_px: Annotated[float, Within(limits.MM_PER_PX)] = 0.2
    seed: int = 0


StopOn = Literal["estimate", "upper"]
STOP_ON: tuple[str, ...] = ("estimate", "upper")


class SafetyConfig(_Section):
    """cf_limit_N: the contact-force alarm threshold; stop_on_limit: above it, insertion stops
    and only retraction is accepted until the force falls below the limit. stop_on: what must
    pass the limit for that, "estimate" (a contact's estimated CF: the red alarm) or "upper"
    (the upper bound of a contact's 90 % interval: the amber "may exceed" alarm already).
    monitor_timeout_s: with no analysed frame published for this long the robot is stopped and
    insertion refused until frames flow again (the forces are not being watched)."""

    cf_limit_N: Annotated[float, Within(limits.CF_LIMIT_N)] = 0.3
    stop_on_limit: bool = True
    stop_on: StopOn = "estimate"
    monitor_timeout_s: Annotated[float, Within(limits.MONITOR_TIMEOUT_S)] = 0.5


class AuthConfig(_Section):
    """Bearer tokens of the three roles; empty ones are generated at first start and kept in
    data_dir/tokens.json."""

    viewer_token: str = ""
    operator_token: str = ""
    researcher_token: str = ""


class LiveConfig(_Section):
    """What the websocket pushes: a downscaled JPEG of the frame at jpeg_rate_hz (0: none),
    jpeg_width_px wide; the centerline decimated to one point per centerline_step_mm; the
    wall force map in bins of cf_map_bin_mm along the wall. analysis: where frames are
    analysed, "thread" (the live loop's own thread; the default while the process mode's
    start-up latency and jitter under load are looked into) or "process" (a worker process,
    so a solve never holds the interpreter the websockets and REST run in)."""

    jpeg_rate_hz: float = Field(default=5.0, ge=0, le=60)
    jpeg_width_px: int = Field(default=640, ge=64, le=3840)
    jpeg_quality: int = Field(default=70, ge=10, le=100)
    centerline_step_mm: float = Field(default=1.0, ge=0.05, le=50)
    cf_map_bin_mm: float = Field(default=1.0, ge=0.05, le=50)
    cf_map_rate_hz: float = Field(default=2.0, gt=0, le=30)
    analysis: Literal["process", "thread"] = "thread"


class RigConfig(_Section):
    """A whole rig config; every section optional."""

    server: ServerConfig = Field(default_factory=ServerConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    robot: RobotSection = Field(default_factory=RobotSection)
    ft_sensor: FTSensorSection = Field(default_factory=FTSensorSection)
    simulation: SimulationConfig = Field(default_factory=SimulationConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    auth: AuthConfig = Field(default_factory=AuthConfig)
    live: LiveConfig = Field(default_factory=LiveConfig)
    calibration: CalibrationConfig | None = None
    base: BaseConfig | None = None
    guidewire: GuidewireConfig | None = None
    segmentation: SegmentationConfig = Field(default_factory=SegmentationConfig)
    model: ModelConfig = Field(default_factory=ModelConfig)

    @field_validator("camera")
    @classmethod
    def _source(cls, v: CameraConfig) -> CameraConfig:
        if v.driver == "opencv" and isinstance(v.source, str) and not v.source.strip():
            raise ValueError("source: give a device index, a video file or a stream URL")
        return v

    @property
    def uses_twin(self) -> bool:
        """Whether any device is simulated (the twin then runs)."""
        return "simulated" in (self.camera.driver, self.robot.driver, self.ft_sensor.driver)

    def database_url(self) -> str:
        """The SQLAlchemy URL: [server] database_url, or SQLite in data_dir."""
        if self.server.database_url:
            return self.server.database_url
        return f"sqlite:///{(self.server.data_dir / 'lumenforce.sqlite').resolve()}"


def _env_overrides(environ: dict[str, str]) -> dict[str, dict[str, Any]]:
    """LUMENFORCE_SECTION__KEY=value pairs as {section: {key: value}} (values parsed as TOML
    scalars when they parse, else kept as strings)."""
    out: dict[str, dict[str, Any]] = {}
    for name, raw in environ.items():
        if not name.startswith(ENV_PREFIX) or "__" not in name:
            continue
        section, _, key = name[len(ENV_PREFIX):].lower().partition("__")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        out.setdefault(section, {})[key] = value
    return out


def rig_config_from_dict(data: dict[str, Any], source: str = "<config>",
                         base_dir: Path | None = None,
                         environ: dict[str, str] | None = None) -> RigConfig:
    """Validate a parsed RIG.toml dict with the environment's overrides applied; relative
    paths of the trial sections resolve against base_dir (default cwd)."""
    merged = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for section, values in _env_overrides(dict(os.environ if environ is None else environ)
                                          ).items():
        current = merged.get(section)
        merged[section] = {**(current if isinstance(current, dict) else {}), **values}
    base = base_dir if base_dir is not None else Path.cwd()
    try:
        config = RigConfig.model_validate(merged, context={"base_dir": base})
    except ValidationError as exc:
        raise RigConfigError(source, *describe_validation_error(exc)) from None
    data_dir = config.server.data_dir
    if not data_dir.is_absolute():
        server = config.server.model_copy(update={"data_dir": (base / data_dir).resolve()})
        config = config.model_copy(update={"server": server})
    return config


def load_rig_config(path: Path | None, environ: dict[str, str] | None = None) -> RigConfig:
    """Read RIG.toml (None: all defaults, the digital twin) and validate it."""
    if path is None:
        return rig_config_from_dict({}, "<defaults>", environ=environ)
    return rig_config_from_dict(read_toml(path, RigConfigError), str(path),
                                path.parent.resolve(), environ)

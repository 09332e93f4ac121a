"""Request and response models of the REST API (pydantic; separate from the ORM models).

Requests forbid unknown keys and NaN/inf so a typo or a bad number is a 422 naming the field.
Units are in the names: mm, deg, s, N, MPa.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, create_model, field_validator

from lumenforce.analysis.config import SegmentationConfig
from lumenforce.bounds import Within, integral_floats_to_int
from lumenforce.core import limits

from .config import StopOn

Target = Literal["RCCA", "RSA", "LCCA", "LSA", "other"]


class _Request(BaseModel):
    """Requests are strict: a number is a JSON number ("5" is refused), no unknown keys."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

    @field_validator("*", mode="before")
    @classmethod
    def _integral(cls, value: Any, info: ValidationInfo) -> Any:
        return integral_floats_to_int(cls, info.field_name, value)


class _Response(BaseModel):
    model_config = ConfigDict(extra="allow")


class Problem(BaseModel):
    """Every error response: `detail` names the problem."""

    detail: str


# -- trials -------------------------------------------------------------------------------------

class TrialCreate(_Request):
    """A new trial: the target artery, the guidewire used, who operates, free notes."""

    target: Target
    guidewire: str = Field(min_length=1, max_length=200)
    operator: str = Field(min_length=1, max_length=200)
    notes: str = Field(default="", max_length=10_000)


class TrialPublic(BaseModel):
    """A trial as stored; times ISO-8601 UTC or null; frames recorded so far; rig: the
    [server] rig_name of the service that recorded it; this_rig: whether that is the rig this
    service runs as (only that rig's service starts and stops it)."""

    id: int
    rig: str
    this_rig: bool
    target: str
    guidewire: str
    operator: str
    notes: str
    status: Literal["created", "recording", "stopped", "interrupted"]
    created_at: str
    started_at: str | None
    stopped_at: str | None
    frames: int


class ReplayImageRef(BaseModel):
    """One camera image of a replay: its id (GET .../replay/images/{id}) and the frame it
    shows."""

    id: int
    frame: int


class ReplayPage(_Response):
    """A trial's replay, whole or one page of it (GET /api/trials/{id}/replay): frames from
    `offset` on (the "frame" messages the live view drew, in time order), how many the trial
    has, and where the next page starts (null: this page reaches the end). The header (trial,
    images, walls_mm, cf_limit_N, cf_map) is in the page at offset 0 only."""

    trial_id: int
    offset: int
    frames: list[dict[str, Any]]
    frames_total: int
    next_offset: int | None
    trial: dict[str, Any] | None = None
    images: list[ReplayImageRef] | None = None
    walls_mm: list[Any] | None = None
    cf_limit_N: float | None = None
    cf_map: dict[str, Any] | None = None


class TrialSummary(_Response):
    """The paper's Table I and II metrics of one trial (null where no frame gives a value):
    contact force (max, mean, force-time integral), F/T resultant (max, mean, integral), wire
    length and deflection, shape error, and the estimate-vs-sensor consistency (mean and max
    of |estimated contact-force sum on the phantom - measured F/T resultant|, N)."""

    trial_id: int
    target: str
    status: str
    frames: int | None = None
    duration_s: float | None = None
    max_cf_N: float | None = None
    mean_cf_N: float | None = None
    cf_time_integral_Ns: float | None = None
    resultant_max_N: float | None = None
    resultant_mean_N: float | None = None
    resultant_integral_Ns: float | None = None
    max_length_mm: float | None = None
    mean_length_mm: float | None = None
    mean_deflection_mm: float | None = None
    shape_rmse_mm: float | None = None
    shape_maxe_mm: float | None = None
    consistency_mean_N: float | None = None
    consistency_max_N: float | None = None


class MetricStats(BaseModel):
    """One metric across trials: n (trials with a value), mean and sample STD (null: n < 2)."""

    n: int
    mean: float | None
    std: float | None


class TargetReport(_Response):
    """Table I across the stopped or interrupted trials of one target artery."""

    target: str
    n_trials: int
    trial_ids: list[int]
    metrics: dict[str, MetricStats]


# -- robot --------------------------------------------------------------------------------------

class JogRequest(_Request):
    """Jog velocities: insertion (mm/s, + advances the wire) and rotation (deg/s). A jog lapses
    300 ms after the last one unless renewed (deadman)."""

    insertion_mm_s: Annotated[float, Field(ge=-limits.SPEED_MM_S.hi, le=limits.SPEED_MM_S.hi)]
    rotation_deg_s: Annotated[float, Field(ge=-limits.ROTATION_DEG_S.hi,
                                           le=limits.ROTATION_DEG_S.hi)] = 0.0


class TareRequest(_Request):
    """A tare of the F/T sensor: average it for duration_s (default [ft_sensor] tare_s).
    force: tare even when the live estimate shows the wire touching the wall (or cannot tell):
    the answer's warning then says why the bias may include a load."""

    duration_s: Annotated[float | None, Field(ge=limits.TARE_S.lo, le=limits.TARE_S.hi)] = None
    force: bool = False


class FTBias(BaseModel):
    fx_N: float
    fy_N: float
    fz_N: float
    tx_Nmm: float
    ty_Nmm: float
    tz_Nmm: float


class TarePublic(BaseModel):
    """The bias now subtracted from every F/T sample (N, N*mm; zeros: never tared), when it
    was taken (unix s), from how many samples over how long (s), and a warning for a forced
    tare."""

    bias: FTBias
    tared_unix_s: float | None
    samples: int
    duration_s: float
    pending: bool
    warning: str = ""


class RobotPublic(BaseModel):
    """Measured robot state (positions mm/deg, velocities mm/s, deg/s) and the jog pad's."""

    t_s: float
    insertion_mm: float
    rotation_deg: float
    insertion_mm_s: float
    rotation_deg_s: float
    state: str
    message: str
    jog_active: bool
    estop: bool
    insert_blocked: bool
    last_cf_N: float | None


class JogResult(RobotPublic):
    """After a jog: the velocities the robot accepted and why they differ (null: unchanged)."""

    accepted_insertion_mm_s: float
    accepted_rotation_deg_s: float
    reason: str | None
    deadman_s: float


# -- configuration ------------------------------------------------------------------------------

class ScaleCalibrationIn(_Request):
    """A scale calibration: mm per pixel (the same in x and y)."""

    mm_per_px: Annotated[float, Within(limits.MM_PER_PX)]


Row3 = Annotated[list[Annotated[float, Field(ge=-1e9, le=1e9)]], Field(min_length=3,
                                                                         max_length=3)]


class HomographyCalibrationIn(_Request):
    """A plane homography: the 3x3 matrix from pixels [x, y, 1] to mm (invertible)."""

    homography: Annotated[list[Row3], Field(min_length=3, max_length=3)]


CalibrationIn = ScaleCalibrationIn | HomographyCalibrationIn
"""Pixel -> mm calibration: exactly one of a scale (mm/px) and a 3x3 homography."""


class CalibrationPublic(BaseModel):
    """The calibration in use: its kind, scale or matrix, the nominal mm/px, and its source
    ("config", "twin" or "api")."""

    kind: Literal["scale", "homography", "file"]
    mm_per_px: float | None
    homography: list[list[float]] | None
    file: str | None
    mm_per_px_nominal: float
    source: str


class CheckerboardCalibrationPublic(CalibrationPublic):
    """A calibration made from checkerboard images: the calibration now in use, with the
    reprojection RMS (px) and the plane's fit RMS (mm), how many images, the board (inner
    corners) and square (mm), whether a lens model was fitted (>= 3 images) and its notes."""

    rms_px: float | None
    plane_rms_mm: float
    images: int
    board: list[int]
    square_mm: float
    lens_model: bool
    notes: list[str]


class GuidewireProfileIn(_Request):
    """Choose a built-in guidewire profile (an EI CSV is uploaded as text/csv instead)."""

    profile: str = Field(min_length=1, max_length=200)
    diameter_mm: Annotated[float | None, Within(limits.DIAMETER_MM)] = None


class GuidewirePublic(BaseModel):
    """The guidewire profile in use: its name or uploaded file, diameter (mm), the EI
    table [[distance_from_tip_mm, EI_Nmm2], ...] and the EI tolerance the force intervals use
    (the relative half-width of the true EI's 90 % range)."""

    profile: str
    diameter_mm: float
    csv: bool
    ei_profile: list[list[float]]
    ei_tolerance: float
    source: str


class SegmentationPublic(_Response):
    """The segmentation settings in use (the keys of TRIAL.toml [segmentation])."""


def _optional_fields_of(model: type[BaseModel], skip: tuple[str, ...]) -> dict[str, Any]:
    """The fields of a config model as optional request fields with the same types and
    bounds (the Within metadata keeps the range in the schema and the check); read the
    request with model_dump(exclude_unset=True)."""
    out: dict[str, Any] = {}
    for name, info in model.model_fields.items():
        if name in skip:
            continue
        annotation: Any = info.annotation
        for meta in info.metadata:
            annotation = Annotated[annotation, meta]
        # optional (a default that is never validated) but not nullable unless the config's
        # own type is: null is a value ("canny_high": null = automatic), not "leave as is"
        out[name] = (annotation, Field(default=None, description=info.description))
    return out


SegmentationIn = create_model(  # type: ignore[call-overload]
    "SegmentationIn", __base__=_Request, __doc__="Segmentation keys to change (those of "
    "TRIAL.toml [segmentation] but roadmap: POST /api/config/roadmap recaptures it); the "
    "keys given replace the present ones.",
    **_optional_fields_of(SegmentationConfig, ("roadmap",)))


class RoadmapPublic(BaseModel):
    """A roadmap: its size (px), when it was taken (unix s), wire pixels seen in it (a wire in
    the roadmap hides the walls it lies on) and its source ("twin", "camera" or its file)."""

    width_px: int
    height_px: int
    captured_unix_s: float
    wire_px: int
    source: str


class SafetyIn(_Request):
    """The CF limit (N), whether exceeding it stops insertion and, optionally (absent: as
    it is), on what: "estimate" (a contact's estimated CF) or "upper" (the upper bound of a
    contact's 90 % interval, the amber "may exceed" level)."""

    cf_limit_N: Annotated[float, Within(limits.CF_LIMIT_N)]
    stop_on_limit: bool
    stop_on: StopOn | None = None  # absent (or null): the present setting is kept


class SafetyPublic(BaseModel):
    cf_limit_N: float
    stop_on_limit: bool
    stop_on: StopOn


# -- health -------------------------------------------------------------------------------------

class Liveness(BaseModel):
    """The service answers (no token needed; send one for the details)."""

    model_config = ConfigDict(extra="forbid")
    status: Literal["ok"]


class DevicePublic(BaseModel):
    name: str
    kind: str
    ok: bool
    message: str


class HealthPublic(_Response):
    """Overall status ("ok" when every device, the loop and the recorder are fine and no
    device alarm is active, else "degraded"), per-device status (a simulated device says
    so), loop rate and latency, the recorder's backlog, every alarm's state, connected
    websocket clients and the recording trial."""

    status: Literal["ok", "degraded"]
    monitor: dict[str, Any]
    devices: list[DevicePublic]
    loop: dict[str, Any]
    recorder: dict[str, Any]
    alarms: list[dict[str, Any]]
    clients: int
    recording_trial: int | None

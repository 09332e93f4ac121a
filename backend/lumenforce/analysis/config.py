"""Trial configuration (TRIAL.toml) of `lumenforce analyze`: pydantic models and the loader.

Sections [calibration], [base] and [guidewire] are required; [segmentation], [model] and
[video] are optional. Unknown keys are allowed (kept in ``model_extra``). Relative paths
(calibration.file, a CSV guidewire.profile, segmentation.roadmap) resolve against the TOML's
folder. Every problem raises :class:`TrialConfigError` "FILE: dotted.key: reason".
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import fields as dc_fields
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from lumenforce.bounds import Within, integral_floats_to_int
from lumenforce.core import limits
from lumenforce.core.calibration import Calibration
from lumenforce.core.profiles import ALIASES, PROFILES, UnknownProfileError, get_profile
from lumenforce.core.segmentation.types import SegmentationParams
from lumenforce.errors import LumenForceError
from lumenforce.io.calibration_json import load_calibration
from lumenforce.io.profile_csv import read_ei_profile_csv, read_ei_spread

_SEG = SegmentationParams()
MAX_LIVE_ELEMENTS = 2000  # a frame's solve stays bounded (the default 100 is exact to 1e-5)
OddKernelPx = Literal[1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31]
"""A Gaussian kernel size: odd, within core.limits.BLUR_KSIZE_PX (listed, so that the JSON
schema says exactly what is allowed)."""


class TrialConfigError(LumenForceError, ValueError):
    """An unusable trial config; ``path`` is the TOML file, ``key`` the dotted key (or None)."""

    def __init__(self, path: str, key: str | None, message: str) -> None:
        self.path, self.key, self.reason = path, key, message
        super().__init__(f"{path}: {key}: {message}" if key else f"{path}: {message}")


def _under_base(value: str | Path, info: ValidationInfo) -> Path:
    """``value`` resolved against the TOML's folder (validation context ``base_dir``)."""
    return (Path((info.context or {}).get("base_dir", ".")) / Path(value).expanduser()).resolve()


def _resolve(value: Any, info: ValidationInfo, what: str) -> Path:
    """A path string resolved by :func:`_under_base`; the file must exist."""
    if not isinstance(value, str | Path) or not str(value).strip():
        raise ValueError(f"must be {what}, got {value!r}")
    path = _under_base(value, info)
    if not path.is_file():
        raise ValueError(f"file not found: {path}")
    return path


class _Section(BaseModel):
    model_config = ConfigDict(strict=True, allow_inf_nan=False, extra="allow", frozen=True)

    @field_validator("*", mode="before")
    @classmethod
    def _integral(cls, value: Any, info: ValidationInfo) -> Any:
        return integral_floats_to_int(cls, info.field_name, value)


class CalibrationConfig(_Section):
    """Pixel -> mm mapping: exactly one of a scale [mm/px], a 3x3 homography or a file."""

    mm_per_px: Annotated[float | None, Within(limits.MM_PER_PX)] = None
    homography: list[list[float]] | None = None
    file: Path | None = None

    @field_validator("homography", mode="before")
    @classmethod
    def _homography_shape(cls, v: Any) -> Any:
        ok = (isinstance(v, list) and len(v) == 3
              and all(isinstance(r, list) and len(r) == 3 for r in v))
        if v is not None and not ok:
            raise ValueError(f"must be a 3x3 list of numbers [[..],[..],[..]], got {v!r}")
        return v

    @field_validator("homography")
    @classmethod
    def _homography_invertible(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is not None and (not np.all(np.isfinite(v)) or np.linalg.cond(v) > 1e12):
            raise ValueError("is singular (not invertible)")
        return v

    @field_validator("file", mode="before")
    @classmethod
    def _file(cls, v: Any, info: ValidationInfo) -> Any:
        return None if v is None else _resolve(v, info, "a calibration file path")

    @model_validator(mode="after")
    def _exactly_one(self) -> CalibrationConfig:
        given = [k for k in ("mm_per_px", "homography", "file") if getattr(self, k) is not None]
        if len(given) != 1:
            got = "none" if not given else " and ".join(given)
            raise ValueError(f"give exactly one of mm_per_px, homography, file (got {got})")
        return self

    @property
    def kind(self) -> Literal["scale", "homography", "file"]:
        """Which calibration was given."""
        if self.mm_per_px is not None:
            return "scale"
        return "homography" if self.homography is not None else "file"

    def to_calibration(self) -> Calibration:
        """The Calibration this section gives (a scale, a homography or the file's)."""
        if self.mm_per_px is not None:
            return Calibration.from_scale(float(self.mm_per_px))
        if self.homography is not None:
            return Calibration.from_homography(np.asarray(self.homography, dtype=float))
        assert self.file is not None  # the section allows exactly one of the three
        return load_calibration(self.file)

    def matrix(self) -> np.ndarray | None:
        """3x3 px -> mm homography (scale: diag(s, s, 1), no axis flip); None for a file."""
        if self.mm_per_px is not None:
            return np.diag([self.mm_per_px, self.mm_per_px, 1.0])
        return None if self.homography is None else np.array(self.homography, dtype=float)


class BaseConfig(_Section):
    """Where the modelled window starts: pixel [x, y] (x right, y down)."""

    point_px: list[Annotated[float, Within(limits.IMAGE_PX)]]

    @field_validator("point_px", mode="before")
    @classmethod
    def _pair(cls, v: Any) -> Any:
        if not isinstance(v, list) or len(v) != 2:
            raise ValueError(f"must be [x, y] (2 numbers), got {v!r}")
        return v


DEFAULT_EI_TOLERANCE = 0.15  # EI's 90 % relative range where neither maker nor test gives one


class GuidewireConfig(_Section):
    """Guidewire: built-in profile name (PROFILES/ALIASES) or EI CSV path; outer diameter [mm].

    A built-in name wins over a file of the same name; a CSV ``profile`` is stored resolved.
    """

    profile: str = Field(min_length=1, max_length=1000)
    diameter_mm: Annotated[float, Within(limits.DIAMETER_MM)] = 0.89
    # the relative half-width of the 90 % range of the true EI around the profile (0: exact);
    # unset: an ei-from-bending CSV's own spread, else DEFAULT_EI_TOLERANCE. It widens every
    # force's interval (at a measured deflection the forces scale with EI)
    ei_tolerance: Annotated[float | None, Within(limits.EI_TOLERANCE)] = None
    _csv_path: Path | None = PrivateAttr(None)
    _ei_table: list[list[float]] | None = PrivateAttr(None)
    _ei_spread: float | None = PrivateAttr(None)

    @field_validator("profile")
    @classmethod
    def _profile(cls, name: str, info: ValidationInfo) -> str:
        if name in PROFILES or name in ALIASES:
            return name
        path = _under_base(name, info)
        if not path.is_file():
            try:
                get_profile(name)
            except UnknownProfileError as exc:
                raise ValueError(f"{exc}; and no such CSV file {path}") from None
        try:
            read_ei_profile_csv(path)
        except LumenForceError as exc:
            raise ValueError(f"EI profile CSV: {exc}") from None
        return str(path)

    @model_validator(mode="after")
    def _load_csv(self) -> GuidewireConfig:
        if self.profile not in PROFILES and self.profile not in ALIASES:
            self._csv_path = Path(self.profile)
            self._ei_table = read_ei_profile_csv(self._csv_path)
            self._ei_spread = read_ei_spread(self._csv_path)
        return self

    @property
    def tolerance(self) -> float:
        """The EI tolerance in use: the key's, else the CSV's measured spread, else
        DEFAULT_EI_TOLERANCE (a maker's profile with no stated tolerance)."""
        if self.ei_tolerance is not None:
            return float(self.ei_tolerance)
        if self._ei_spread is not None:
            return min(self._ei_spread, limits.EI_TOLERANCE.hi)
        return DEFAULT_EI_TOLERANCE

    @property
    def csv_path(self) -> Path | None:
        """The resolved CSV file of a CSV profile, None for a built-in profile."""
        return self._csv_path

    def case_fields(self) -> dict:
        """Solver case keys of this wire (see :meth:`TrialConfig.guidewire_case_fields`)."""
        if self._ei_table is not None:
            return {"ei_profile": [list(r) for r in self._ei_table],
                    "diameter_mm": self.diameter_mm}
        fields = get_profile(self.profile).case_fields()
        fields["diameter_mm"] = self.diameter_mm
        return fields


class SegmentationConfig(_Section):
    """Segmentation settings; the tuning keys default to :class:`SegmentationParams`."""

    wire_polarity: Literal["dark", "bright"] = "dark"
    wire_threshold: Literal["otsu"] | Annotated[int, Field(ge=0, le=255)] = "otsu"
    contact_distance_px: Annotated[float, Within(limits.CONTACT_DISTANCE_PX)] = \
        _SEG.contact_distance_px
    roadmap: Literal["first_frame"] | Path = "first_frame"
    blur_ksize: OddKernelPx = _SEG.blur_ksize  # type: ignore[assignment]
    canny_aperture: Literal[3, 5, 7] = _SEG.canny_aperture  # type: ignore[assignment]
    canny_ratio: Annotated[float, Within(limits.CANNY_RATIO)] = _SEG.canny_ratio
    canny_high: Annotated[float | None, Within(limits.CANNY_HIGH)] = _SEG.canny_high
    morph_kernel_px: Annotated[int, Within(limits.MORPH_KERNEL_PX)] = _SEG.morph_kernel_px
    step_px: Annotated[float, Within(limits.STEP_PX)] = _SEG.step_px
    window_half_px: Annotated[float, Within(limits.WINDOW_HALF_PX)] = _SEG.window_half_px
    min_run_px: Annotated[int, Within(limits.MIN_RUN_PX)] = _SEG.min_run_px
    max_gap_steps: Annotated[int, Within(limits.MAX_GAP_STEPS)] = _SEG.max_gap_steps
    base_fit_px: Annotated[float, Within(limits.BASE_FIT_PX)] = _SEG.base_fit_px

    @field_validator("wire_threshold", mode="before")
    @classmethod
    def _threshold(cls, v: Any) -> Any:
        if v == "otsu" or (type(v) is int and 0 <= v <= 255):
            return v
        raise ValueError(f"must be \"otsu\" or an integer gray level 0-255, got {v!r}")

    @field_validator("roadmap", mode="before")
    @classmethod
    def _roadmap(cls, v: Any, info: ValidationInfo) -> Any:
        return v if v == "first_frame" else _resolve(v, info, "\"first_frame\" or an image path")

    @field_validator("blur_ksize", mode="before")
    @classmethod
    def _odd(cls, v: Any) -> Any:
        if isinstance(v, bool) or (type(v) is int and not (
                v % 2 == 1 and limits.BLUR_KSIZE_PX.contains(v))):
            raise ValueError(f"must be odd and in {limits.BLUR_KSIZE_PX.describe()}, got {v}")
        return v

    def params(self) -> SegmentationParams:
        """The segmentation parameters of this section."""
        names = {f.name for f in dc_fields(SegmentationParams)}
        return SegmentationParams(**{k: getattr(self, k) for k in names})


class ModelConfig(_Section):
    """Contact model: "wall" (unilateral wall contacts) or "pinned" (the paper's method)."""

    contact: Literal["wall", "pinned"] = "wall"
    elements: int | None = Field(default=None, ge=1, le=MAX_LIVE_ELEMENTS)


class RobotConfig(_Section):
    """telemetry: the robot's robot.csv for this video (its rotation turns the angled tip's
    rest curvature frame by frame); none: the tip is taken as in its profile (0 deg)."""

    telemetry: Path | None = None

    @field_validator("telemetry", mode="before")
    @classmethod
    def _telemetry(cls, v: Any, info: ValidationInfo) -> Any:
        return None if v is None else _resolve(v, info, "a robot.csv path")


class VideoConfig(_Section):
    """Optional frame rate [1/s] for a PNG folder (or a video that reports none)."""

    fps: Annotated[float | None, Within(limits.CAMERA_FPS)] = None


class TrialConfig(_Section):
    """A whole trial config. ``source`` is the TOML file it came from (or a label)."""

    calibration: CalibrationConfig
    base: BaseConfig
    guidewire: GuidewireConfig
    segmentation: SegmentationConfig = Field(default_factory=SegmentationConfig)
    model: ModelConfig = Field(default_factory=ModelConfig)
    video: VideoConfig = Field(default_factory=VideoConfig)
    robot: RobotConfig = Field(default_factory=RobotConfig)
    _source: str = PrivateAttr("<config>")

    @property
    def source(self) -> str:
        return self._source

    def guidewire_case_fields(self) -> dict:
        """Solver case keys ei_profile, ea_N, kga_N, diameter_mm[, rest_curvature].

        Built-in profile: its EI table, EA [N], kGA [N] and rest curvature [1/mm], with
        diameter_mm from this config. CSV profile: only ei_profile and diameter_mm, so the
        solver defaults apply (EA = E pi d^2 / 4 of diameter_mm, no shear term, straight wire).
        """
        return self.guidewire.case_fields()


_TYPE_MSG = {"float_type": "must be a number", "int_type": "must be an integer",
             "int_from_float": "must be an integer", "string_type": "must be a string",
             "model_type": "must be a table [section]", "dict_type": "must be a table"}
_BOUND_OP = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
             "less_than_equal": "<="}


def _message(err: Mapping[str, Any]) -> str:
    """A short reason for one pydantic error dict."""
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "missing":
        return "section required" if len(err["loc"]) == 1 else "field required"
    if kind == "value_error" and "error" in ctx:
        return str(ctx["error"])
    if kind in _BOUND_OP:
        return f"must be {_BOUND_OP[kind]} {next(iter(ctx.values())):g}, got {value!r}"
    if kind in _TYPE_MSG:
        return f"{_TYPE_MSG[kind]}, got {type(value).__name__} {value!r}"
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')}, got {value!r}"
    if kind == "finite_number":
        return f"must be finite, got {value!r}"
    return f"{err['msg']} (got {value!r})"


def _dotted(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def describe_validation_error(exc: ValidationError) -> tuple[str | None, str]:
    """(dotted key, reason) of the first problem of a pydantic validation error, with a count
    of the others: what config errors show."""
    errors = exc.errors()
    first = errors[0]
    more = f" (and {len(errors) - 1} more problem(s))" if len(errors) > 1 else ""
    return _dotted(first["loc"]) or None, _message(first) + more


def trial_config_from_dict(data: dict, source: str | Path = "<config>",
                           base_dir: str | Path | None = None) -> TrialConfig:
    """Validate a parsed TOML dict; relative paths resolve against ``base_dir`` (default cwd)."""
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    try:
        cfg = TrialConfig.model_validate(data, context={"base_dir": base})
    except ValidationError as exc:
        raise TrialConfigError(str(source), *describe_validation_error(exc)) from None
    cfg._source = str(source)
    return cfg


def read_toml(path: Path, error: type[TrialConfigError] = TrialConfigError) -> dict[str, Any]:
    """The parsed TOML file; unreadable, non-UTF-8 or invalid files raise `error` naming it."""
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise error(str(path), None, f"cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise error(str(path), None, "not a UTF-8 text file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(str(path), None, f"invalid TOML: {exc}") from None


def load_trial_config(path: str | Path) -> TrialConfig:
    """Read and validate TRIAL.toml; errors name the file and the dotted key."""
    path = Path(path)
    return trial_config_from_dict(read_toml(path), path, path.parent)



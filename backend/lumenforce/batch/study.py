"""STUDY.toml of `lumenforce batch`: the trials of a study and the overrides applied to all.

```toml
title = "Stiff wire, all targets"       # optional
[batch]                                 # optional
chunk_frames = 1800                     # trials longer than this run in chunks (0: never)
warmup_frames = 30                      # frames each later chunk re-analyses before its start
[database]                              # optional: for trials given by their id
url = "sqlite:////data/lumenforce.db"
[[trial]]
name = "rcca-01"                        # optional, default: the input's folder name
input = "trials/rcca-01/video.mp4"      # a video or a PNG folder, as for analyze
config = "trials/rcca-01/trial.toml"    # TRIAL.toml (not with trial_id)
fps = 30                                # optional, as analyze --fps
target = "RCCA"                         # optional: the report's grouping (else [trial] target)
resultant = "trials/rcca-01/resultant.csv"  # optional F/T file (default: beside the input)
[[trial]]
trial_id = 12                           # a trial of the service's database: its settings
input = "recordings/trial-12.mp4"       # and labels from there, its frames from this video
[overrides.guidewire]                   # optional: keys applied over every trial's config
profile = "stiff-035"
```

Paths resolve against STUDY.toml's folder. Structural problems raise StudyError naming the
file and the key; a trial whose own files are unusable becomes a failed trial (resolve_trial),
so one bad trial does not stop the study.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..analysis.config import (
    TrialConfig,
    TrialConfigError,
    describe_validation_error,
    read_toml,
    trial_config_from_dict,
)
from ..bounds import Within
from ..core import limits
from ..core.profiles import ALIASES, PROFILES
from ..errors import LumenForceError
from ..service.config import TARGETS

OVERRIDABLE = ("guidewire", "segmentation", "model")
"""The TRIAL.toml sections a study may override for all its trials."""
_PATH_KEYS = {("guidewire", "profile"), ("segmentation", "roadmap")}
"""Override keys that may name a file (resolved against STUDY.toml, not each TRIAL.toml)."""
REPORT_FOLDER = "study"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")


class StudyError(TrialConfigError):
    """An unusable STUDY.toml: names the file and the dotted key."""


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)


class BatchSettings(_Strict):
    """How trials are split: chunks of chunk_frames frames (0: whole trials), each later chunk
    warm-started by re-analysing the warmup_frames frames before it."""

    chunk_frames: Annotated[int, Field(ge=0, le=1_000_000)] = 1800
    warmup_frames: Annotated[int, Field(ge=0, le=10_000)] = 30


class DatabaseSettings(_Strict):
    url: str = Field(min_length=1, max_length=2000)


class TrialEntry(_Strict):
    """One [[trial]] of STUDY.toml, as written (paths not yet resolved)."""

    name: str | None = None
    input: str | None = Field(None, min_length=1, max_length=4000)
    config: str | None = Field(None, min_length=1, max_length=4000)
    trial_id: Annotated[int, Field(ge=1)] | None = None
    database: str | None = Field(None, min_length=1, max_length=2000)
    fps: Annotated[float, Within(limits.CAMERA_FPS)] | None = None
    target: str | None = Field(None, min_length=1, max_length=100)
    guidewire: str | None = Field(None, min_length=1, max_length=200)
    resultant: str | None = Field(None, min_length=1, max_length=4000)

    @model_validator(mode="after")
    def _source(self) -> TrialEntry:
        if self.trial_id is None and self.config is None:
            raise ValueError("give config (a TRIAL.toml) or trial_id (a database trial)")
        if self.trial_id is not None and self.config is not None:
            raise ValueError("give config or trial_id, not both")
        if self.input is None:
            raise ValueError("input (a video or a PNG folder) is required"
                             + (": the database keeps no full-rate frames of a trial, only "
                                "the replay's downscaled images" if self.trial_id else ""))
        if self.name is not None and not _NAME.fullmatch(self.name):
            raise ValueError(f"name {self.name!r}: letters, digits, '.', '_' and '-' only "
                             "(it names the trial's output folder)")
        return self


class StudyFile(_Strict):
    title: str = Field("Study", min_length=1, max_length=200)
    batch: BatchSettings = Field(default_factory=BatchSettings)
    database: DatabaseSettings | None = None
    trial: list[TrialEntry] = Field(min_length=1, max_length=100_000)
    overrides: dict[str, dict[str, Any]] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _overrides(self) -> StudyFile:
        unknown = sorted(set(self.overrides) - set(OVERRIDABLE))
        if unknown:
            raise ValueError(f"overrides.{unknown[0]}: not overridable (only "
                             f"{', '.join(OVERRIDABLE)})")
        return self


@dataclass(frozen=True)
class Study:
    """A parsed STUDY.toml: `folder` is where its relative paths start."""

    path: Path
    folder: Path
    title: str
    batch: BatchSettings
    database_url: str | None
    entries: tuple[TrialEntry, ...]
    names: tuple[str, ...]
    overrides: dict[str, dict[str, Any]]


@dataclass(frozen=True)
class StudyTrial:
    """One trial, resolved: its frames, its settings (the TRIAL.toml's table with the study's
    overrides, relative paths against config_dir) and its report labels."""

    name: str
    input: Path
    config_data: dict[str, Any]
    config_dir: Path
    config_source: str
    fps: float | None
    target: str
    guidewire: str
    resultant: Path | None

    def load_config(self) -> TrialConfig:
        """The validated trial config (TrialConfigError naming the source and key)."""
        return trial_config_from_dict(copy.deepcopy(self.config_data), self.config_source,
                                      self.config_dir)


def load_study(path: str | Path) -> Study:
    """Read and check STUDY.toml (StudyError naming the file and key)."""
    path = Path(path)
    data = read_toml(path, StudyError)
    try:
        parsed = StudyFile.model_validate(data)
    except ValidationError as exc:
        raise StudyError(str(path), *describe_validation_error(exc)) from None
    folder = path.resolve().parent
    names: list[str] = []
    for k, entry in enumerate(parsed.trial):
        name = entry.name or _default_name(entry)
        if not _NAME.fullmatch(name) or name == REPORT_FOLDER:
            raise StudyError(str(path), f"trial[{k}].name", f"{name!r} cannot name an output "
                             f"folder (give name = ..., not {REPORT_FOLDER!r})")
        if name in names:
            raise StudyError(str(path), f"trial[{k}].name", f"{name!r} is also trial "
                             f"[{names.index(name)}]'s name: each trial needs its own folder")
        names.append(name)
        if entry.trial_id is not None and entry.database is None and parsed.database is None:
            raise StudyError(str(path), f"trial[{k}].database", "a trial_id needs a database "
                             "url (database = ..., or [database] url)")
    return Study(path, folder, parsed.title, parsed.batch,
                 parsed.database.url if parsed.database else None, tuple(parsed.trial),
                 tuple(names), _resolved_overrides(parsed.overrides, folder))


def _default_name(entry: TrialEntry) -> str:
    if entry.trial_id is not None:
        return f"trial-{entry.trial_id}"
    source = Path(entry.input or "")
    folder = source.name if source.suffix == "" else source.parent.name
    return re.sub(r"[^A-Za-z0-9._-]", "_", folder or source.stem).lstrip("._-") or "trial"


def _resolved_overrides(overrides: dict[str, dict[str, Any]], folder: Path
                        ) -> dict[str, dict[str, Any]]:
    """Override values naming a file become absolute paths (against STUDY.toml's folder)."""
    out = copy.deepcopy(overrides)
    for section, key in _PATH_KEYS:
        value = out.get(section, {}).get(key)
        if not isinstance(value, str) or value == "first_frame" or value in PROFILES \
                or value in ALIASES:
            continue
        out[section][key] = str((folder / Path(value).expanduser()).resolve())
    return out


def resolve_trial(study: Study, k: int) -> StudyTrial:
    """Trial k with its settings checked (TrialConfigError/LumenForceError naming the cause)."""
    return resolve_trial_config(study, k)[0]


def resolve_trial_config(study: Study, k: int) -> tuple[StudyTrial, TrialConfig]:
    """Trial k and its validated config (see resolve_trial)."""
    entry, name = study.entries[k], study.names[k]
    assert entry.input is not None  # checked by TrialEntry
    source = (study.folder / Path(entry.input).expanduser()).resolve()
    if not source.exists():
        raise LumenForceError(f"{name}: input {source}: no such video file or frame folder")
    labels: dict[str, Any] = {}
    if entry.trial_id is not None:
        from .db_trials import database_trial

        url = entry.database or study.database_url
        assert url is not None  # checked by load_study
        data, labels = database_trial(url, entry.trial_id)
        config_dir, config_source = study.folder, f"{url} trial {entry.trial_id}"
    else:
        assert entry.config is not None
        config_path = (study.folder / Path(entry.config).expanduser()).resolve()
        data = read_toml(config_path)
        config_dir, config_source = config_path.parent, str(config_path)
        trial_table = data.get("trial")
        if isinstance(trial_table, dict) and isinstance(trial_table.get("target"), str):
            labels["target"] = trial_table["target"]
    for section, values in study.overrides.items():
        table = data.setdefault(section, {})
        if not isinstance(table, dict):
            raise TrialConfigError(config_source, section, "must be a table [section]")
        table.update(copy.deepcopy(values))
    trial = StudyTrial(name, source, data, config_dir, config_source, entry.fps,
                       target_label(entry.target or labels.get("target")), "", None)
    config = trial.load_config()  # raises for an unusable config, naming the key
    profile = config.guidewire.profile
    guidewire = entry.guidewire or (Path(profile).stem if profile not in PROFILES
                                    and profile not in ALIASES else profile)
    resultant = (study.folder / Path(entry.resultant).expanduser()).resolve() \
        if entry.resultant else _beside(source, "resultant.csv")
    if entry.resultant and (resultant is None or not resultant.is_file()):
        raise LumenForceError(f"{name}: resultant {resultant}: no such file")
    return StudyTrial(name, source, data, config_dir, config_source, entry.fps, trial.target,
                      guidewire, resultant), config


def target_label(target: str | None) -> str:
    """The report's target: a known artery in its usual spelling ("rcca" -> "RCCA"), any
    other label as given, "unknown" when there is none."""
    if not target:
        return "unknown"
    known = {t.upper(): t for t in TARGETS}
    return known.get(target.strip().upper(), target.strip())


def _beside(source: Path, file_name: str) -> Path | None:
    """file_name in the input's trial folder (a video's folder, a PNG folder's parent)."""
    candidate = source.parent / file_name
    return candidate if candidate.is_file() else None

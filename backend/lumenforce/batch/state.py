"""What a batch run keeps between runs, under DIR/.batch/<trial>/: the trial's plan (its
fingerprint and chunks), each finished chunk and the trial's outcome. Every file is written
to a temporary name and renamed, so a killed run leaves whole files or none."""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import pickle
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .. import __version__
from ..analysis.config import TrialConfig
from ..errors import LumenForceError
from .study import StudyTrial

STATE_FOLDER = ".batch"
_PICKLE_VERSION = 1


def trial_state_dir(out_dir: Path, name: str) -> Path:
    return out_dir / STATE_FOLDER / name


def write_atomic(path: Path, data: bytes) -> None:
    """Write data to path by a rename (a reader never sees half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, value: Any) -> None:
    write_atomic(path, (json.dumps(value, indent=1, allow_nan=False) + "\n").encode())


def read_json(path: Path) -> Any | None:
    """The JSON file's value, None if missing or unreadable (then it is redone)."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def write_pickle(path: Path, value: Any) -> None:
    write_atomic(path, pickle.dumps((_PICKLE_VERSION, value), protocol=pickle.HIGHEST_PROTOCOL))


def read_pickle(path: Path) -> Any | None:
    """A value write_pickle kept, None if missing, unreadable or of another version."""
    try:
        version, value = pickle.loads(path.read_bytes())
    except (OSError, EOFError, ValueError, TypeError, pickle.UnpicklingError, AttributeError,
            ImportError):
        return None
    return value if version == _PICKLE_VERSION else None


def _stat(path: Path) -> list[Any]:
    """What identifies a file's content cheaply: its size and modification time."""
    try:
        st = path.stat()
    except OSError:
        return [str(path), None]
    return [str(path), st.st_size, st.st_mtime_ns]


def _input_stats(source: Path) -> list[Any]:
    if source.is_dir():
        return [_stat(p) for p in sorted(source.iterdir()) if p.suffix.lower() == ".png"]
    return [_stat(source)]


def _config_files(config: TrialConfig) -> list[Any]:
    """The files a trial config reads (calibration, EI CSV, roadmap, robot telemetry)."""
    found: list[Any] = []

    def walk(value: Any) -> None:
        if isinstance(value, Path):
            found.append(_stat(value))
        elif isinstance(value, dict):
            for v in value.values():
                walk(v)
        elif isinstance(value, list | tuple):
            for v in value:
                walk(v)
    walk(config.model_dump())
    profile = Path(config.guidewire.profile)
    if profile.is_absolute():
        found.append(_stat(profile))
    return found


def fingerprint(trial: StudyTrial, config: TrialConfig, chunks: list[tuple[int, int | None]],
                warmup_frames: int) -> str:
    """A hash of everything a trial's results depend on: its frames, its settings and the
    files they name, its chunks and this LumenForce's version."""
    content = {"input": _input_stats(trial.input), "config": trial.config_data,
               "config_dir": str(trial.config_dir), "files": _config_files(config),
               "fps": trial.fps, "chunks": chunks, "warmup_frames": warmup_frames,
               "version": __version__}
    text = json.dumps(content, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def replace_folder(staging: Path, target: Path) -> None:
    """Put the finished folder `staging` at `target`, replacing an older one (renames only:
    the old outputs stay whole until the new ones are in place)."""
    old = staging.with_name(staging.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if target.exists():
        os.replace(target, old)
    os.replace(staging, target)
    if old.exists():
        shutil.rmtree(old)


class OutputInUse(LumenForceError):
    """Another `lumenforce batch` is writing into the same output folder."""


@contextmanager
def output_lock(out_dir: Path) -> Iterator[None]:
    """Hold DIR for this run (an OS lock on DIR/.batch/batch.lock, released when the process
    ends, killed or not): two runs into one DIR would redo and overwrite each other's work."""
    path = out_dir / STATE_FOLDER / "batch.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+", encoding="utf-8") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "?"
            raise OutputInUse(f"--out {out_dir} is in use by another lumenforce batch (pid "
                              f"{holder}); wait for it to end or give another folder") from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)

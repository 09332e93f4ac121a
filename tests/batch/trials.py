"""Small studies for the batch tests: rendered trials (PNG frames of a wire shaped by known
loads, an empty-vessel roadmap and a trial.toml) and the STUDY.toml listing them."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from lumenforce.sim.load_scenes import SEPARATED_SPECS
from lumenforce.sim.scene import image_scene

from ..support.rendered_trial import write_trial


def render_trial(folder: Path, scene_index: int, frames: int, seed: int = 0,
                 profile: str = "stiff-035") -> tuple[Path, Path]:
    """(PNG folder, trial.toml) of a rendered scene of SEPARATED_SPECS."""
    scene = image_scene(SEPARATED_SPECS[scene_index % len(SEPARATED_SPECS)])
    return write_trial(folder, scene, frames, seed, profile=profile)


def _toml_value(value: Any) -> str:
    return json.dumps(value) if isinstance(value, str | bool) else repr(value)


def write_study(path: Path, trials: list[dict[str, Any]], batch: dict[str, Any] | None = None,
                overrides: dict[str, dict[str, Any]] | None = None, title: str = "test study"
                ) -> Path:
    """A STUDY.toml at path with these [[trial]] tables, [batch] and [overrides.*]."""
    lines = [f"title = {_toml_value(title)}"]
    if batch:
        lines.append("[batch]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in batch.items()]
    for trial in trials:
        lines.append("[[trial]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in trial.items()]
    for section, values in (overrides or {}).items():
        lines.append(f"[overrides.{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def read_rows(path: Path, drop: tuple[str, ...] = ()) -> list[dict[str, str]]:
    """A CSV's rows as dicts of text cells, without the `drop` columns."""
    with path.open(newline="") as fh:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(fh)]


def same_outputs(analyzed: Path, batched: Path) -> None:
    """Assert two trial folders hold the same results: CSVs cell for cell (but the frames'
    timing column), summary.json value for value and the plots pixel for pixel."""
    assert read_rows(batched / "contacts.csv") == read_rows(analyzed / "contacts.csv")
    assert read_rows(batched / "frames.csv", ("seconds",)) == read_rows(
        analyzed / "frames.csv", ("seconds",))
    assert json.loads((batched / "summary.json").read_text()) == json.loads(
        (analyzed / "summary.json").read_text())
    for plot in ("cf_tracks.png", "cf_map.png"):
        a, b = cv2.imread(str(analyzed / plot)), cv2.imread(str(batched / plot))
        assert a is not None and b is not None and a.shape == b.shape, plot
        assert np.array_equal(a, b), plot
    assert sorted(p.name for p in batched.iterdir()) == sorted(p.name for p in
                                                              analyzed.iterdir())

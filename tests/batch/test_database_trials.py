"""A study trial given by its id in the service's database: analysed with the settings the
trial was recorded with (kept at its start) and reported under its target."""

from __future__ import annotations

import pytest

from lumenforce.analysis.config import load_trial_config
from lumenforce.analysis.run import analyze_video
from lumenforce.batch.chunks import Chunk, analyze_chunk, stitch
from lumenforce.batch.study import load_study, resolve_trial
from lumenforce.errors import LumenForceError
from lumenforce.service.storage import TrialStore
from lumenforce.service.storage.db import make_engine, upgrade

from .trials import read_rows, render_trial, write_study


def _recorded(tmp_path, trial_toml):
    """A database with one trial started with trial_toml's settings, as the service keeps
    them (Runtime.config_snapshot's analysis section); and one never started."""
    url = f"sqlite:///{tmp_path / 'lumenforce.db'}"
    upgrade(url)
    config = load_trial_config(trial_toml)
    snapshot = {"rig_name": "rig", "analysis": {
        "calibration": config.calibration.model_dump(mode="json"), "calibration_source": "config",
        "base_px": list(config.base.point_px),
        "guidewire": config.guidewire.model_dump(mode="json"), "guidewire_source": "config",
        "segmentation": config.segmentation.model_dump(mode="json"),
        "model": config.model.model_dump(mode="json"),
        "roadmap_source": str(config.segmentation.roadmap), "roadmap_unix_s": 0.0}}
    engine = make_engine(url)
    store = TrialStore(engine, "rig")
    started = store.create_trial("LCCA", "stiff-035", "operator")
    store.start_trial(started.id, snapshot)
    store.stop_trial(started.id)
    never = store.create_trial("RSA")
    engine.dispose()
    return url, started.id, never.id


def test_a_database_trial_is_analysed_with_its_recorded_settings(tmp_path):
    video, config = render_trial(tmp_path / "rec", 1, 3)
    url, trial_id, never_id = _recorded(tmp_path, config)
    study = write_study(tmp_path / "STUDY.toml", [
        {"trial_id": trial_id, "database": url, "input": "rec/frames", "fps": 30.0},
        {"trial_id": never_id, "database": url, "input": "rec/frames"},
        {"trial_id": 99, "database": url, "input": "rec/frames"}])
    parsed = load_study(study)
    assert parsed.names == (f"trial-{trial_id}", f"trial-{never_id}", "trial-99")
    trial = resolve_trial(parsed, 0)
    assert trial.target == "LCCA" and trial.guidewire == "stiff-035"
    recorded, written = trial.load_config(), load_trial_config(config)
    for section in ("calibration", "base", "guidewire", "segmentation", "model"):
        assert getattr(recorded, section) == getattr(written, section), section
    with pytest.raises(LumenForceError, match="never started recording"):
        resolve_trial(parsed, 1)
    with pytest.raises(LumenForceError, match="no trial 99"):
        resolve_trial(parsed, 2)

    tally, failure = stitch([analyze_chunk(trial, Chunk(0, 0, None, 0))])
    assert failure is None
    out = tmp_path / "batched"
    out.mkdir()
    tally.write_csvs(out)
    reference = tmp_path / "reference"
    analyze_video(video, config, reference, fps=30.0, warn=lambda _m: None)
    assert read_rows(out / "contacts.csv") == read_rows(reference / "contacts.csv")
    assert read_rows(out / "frames.csv", ("seconds",)) == read_rows(reference / "frames.csv",
                                                                    ("seconds",))


def test_a_database_that_is_not_there_is_named(tmp_path):
    render_trial(tmp_path / "rec", 0, 1)
    study = write_study(tmp_path / "STUDY.toml", [
        {"trial_id": 1, "database": f"sqlite:///{tmp_path / 'nowhere.db'}",
         "input": "rec/frames"}])
    with pytest.raises(LumenForceError, match="no such SQLite file .*nowhere.db"):
        resolve_trial(load_study(study), 0)
    assert not (tmp_path / "nowhere.db").exists()


def test_a_study_needs_the_frames_of_a_database_trial(tmp_path):
    study = write_study(tmp_path / "STUDY.toml", [{"trial_id": 1, "database": "sqlite://"}])
    with pytest.raises(LumenForceError, match="input .* is required: the database keeps no "
                                              "full-rate frames"):
        load_study(study)

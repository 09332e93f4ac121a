"""Fuzzed STUDY.toml files: whatever the tables hold, load_study either reads the study or
raises StudyError naming the file (never another exception), and a study it reads has one
name per trial that can name a folder."""

from __future__ import annotations

import tomlkit
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lumenforce.batch.study import _NAME, REPORT_FOLDER, StudyError, load_study

KEYS = ("name", "input", "config", "fps", "trial_id", "database", "target", "guidewire",
        "resultant", "extra")
scalars = st.one_of(st.text(max_size=12), st.integers(-5, 10**6), st.booleans(),
                    st.floats(allow_nan=False, allow_infinity=False), st.just("a/b.mp4"),
                    st.just("../x"), st.just(".hidden"), st.just(REPORT_FOLDER))
trials = st.lists(st.dictionaries(st.sampled_from(KEYS), scalars, max_size=6), max_size=4)
sections = st.dictionaries(st.sampled_from(("guidewire", "model", "segmentation",
                                            "calibration", "video")),
                           st.dictionaries(st.sampled_from(("profile", "elements", "x")),
                                           scalars, max_size=2), max_size=2)
batch = st.dictionaries(st.sampled_from(("chunk_frames", "warmup_frames", "other")), scalars,
                        max_size=2)


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(trials=trials, overrides=sections, batch_table=batch,
       title=st.one_of(st.none(), scalars))
def test_any_study_file_is_read_or_refused_by_name(tmp_path, trials, overrides, batch_table,
                                                   title):
    doc: dict = {"trial": trials}
    if overrides:
        doc["overrides"] = overrides
    if batch_table:
        doc["batch"] = batch_table
    if title is not None:
        doc["title"] = title
    path = tmp_path / "STUDY.toml"
    path.write_text(tomlkit.dumps(doc))
    try:
        study = load_study(path)
    except StudyError as exc:
        assert str(exc).startswith(str(path))
        return
    assert len(set(study.names)) == len(study.names) == len(trials)
    assert all(_NAME.fullmatch(n) and n != REPORT_FOLDER for n in study.names)

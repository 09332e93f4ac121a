"""Chunked analysis of the recorded twin trial against its one-pass analysis: what stitching
warm-started chunks costs (the figures `lumenforce bench batch` reports)."""

from __future__ import annotations

import pytest

from lumenforce.batch.chunks import analyze_chunk, plan_chunks, stitch
from lumenforce.batch.study import StudyTrial
from lumenforce.bench.batch import chunk_agreement

from .trials import read_rows

ANALYZE_TIMEOUT_S = 900
SIMULATE_TIMEOUT_S = 1200


@pytest.fixture(scope="module")
def one_pass(twin_trial_run):
    """The trial and its one-pass `lumenforce analyze` (started in the background with the
    session, tests/conftest.py)."""
    assert twin_trial_run.wait("first", SIMULATE_TIMEOUT_S) == 0, \
        twin_trial_run.stderr_text("first")
    assert twin_trial_run.wait("analysis", ANALYZE_TIMEOUT_S) == 0, \
        twin_trial_run.stderr_text("analysis")
    return twin_trial_run.out


def test_warm_started_chunks_keep_the_one_pass_ids_and_forces(one_pass):
    trial = one_pass
    frames = len(read_rows(trial / "analysis" / "frames.csv"))
    config_text = (trial / "trial.toml").read_text()
    import tomllib

    study_trial = StudyTrial("twin", trial / "video.mp4", tomllib.loads(config_text), trial,
                             str(trial / "trial.toml"), None, "RCCA", "stiff-035", None)
    chunks = plan_chunks(frames, 300, 30)
    assert len(chunks) == 3 and chunks[1].warm_start == 270
    tally, failure = stitch([analyze_chunk(study_trial, c) for c in chunks])
    assert failure is None and tally.frames == frames
    assert [r["frame"] for r in tally.frame_rows] == list(range(frames))
    figures = chunk_agreement(read_rows(trial / "analysis" / "contacts.csv"),
                              [{k: str(v) for k, v in r.items()} for r in tally.contact_rows])
    assert figures["matched"] > 500
    assert figures["same_id"] >= 0.99, figures
    assert figures["max_df_N"] <= 0.002, figures
    assert figures["unmatched"] <= 2, figures

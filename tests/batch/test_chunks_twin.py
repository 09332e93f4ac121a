"""Chunked analysis of the recorded twin trial against its one-pass analysis: what stitching
warm-started chunks costs (the figures `lumenforce bench batch` reports)."""

from __future__ import annotations

import tomllib

import pytest

from lumenforce.batch.chunks import Chunk, analyze_chunk, plan_chunks, stitch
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
    """Frames 150-599 (the wire meets the walls from frame ~200 on) in three chunks of 150,
    each later one warm-started from 30 frames before its border."""
    trial = one_pass
    reference = read_rows(trial / "analysis" / "contacts.csv")
    assert not [r for r in reference if int(r["frame"]) < 150]  # ids start at 1 in both
    study_trial = StudyTrial("twin", trial / "video.mp4",
                             tomllib.loads((trial / "trial.toml").read_text()), trial,
                             str(trial / "trial.toml"), None, "RCCA", "stiff-035", None)
    chunks = [Chunk(0, 150, 300, 150), Chunk(1, 300, 450, 270), Chunk(2, 450, 600, 420)]
    tally, failure = stitch([analyze_chunk(study_trial, c) for c in chunks])
    assert failure is None
    assert [r["frame"] for r in tally.frame_rows] == list(range(150, 600))
    figures = chunk_agreement([r for r in reference if int(r["frame"]) < 600],
                              [{k: str(v) for k, v in r.items()} for r in tally.contact_rows])
    assert figures["matched"] > 200
    assert figures["same_id"] >= 0.99, figures
    assert figures["max_df_N"] <= 0.002, figures
    assert figures["unmatched"] <= 2, figures


def test_the_plan_splits_long_trials_and_leaves_no_sliver():
    assert plan_chunks(None, 100, 30) == [Chunk(0, 0, None, 0)]
    assert plan_chunks(100, 100, 30) == [Chunk(0, 0, None, 0)]
    assert plan_chunks(250, 100, 30) == [Chunk(0, 0, 100, 0), Chunk(1, 100, 200, 70),
                                         Chunk(2, 200, None, 170)]
    # 210 frames: the last 10 join the chunk before them
    assert plan_chunks(210, 100, 30) == [Chunk(0, 0, 100, 0), Chunk(1, 100, None, 70)]
    assert plan_chunks(250, 0, 30) == [Chunk(0, 0, None, 0)]

"""The two Dask tasks of a batch: analyse one chunk of a trial, and finish a trial (stitch its
chunks and write its outputs as `lumenforce analyze --out` does). Both run on the workers
and keep their results in DIR/.batch/<trial>/ (the workers see the study's files and DIR
at the same paths: one machine, or a shared filesystem)."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..analysis.run import decoding_extra
from .chunks import PROGRESS_TOPIC, Chunk, ChunkResult, analyze_chunk, stitch
from .report import trial_metrics
from .state import read_pickle, replace_folder, trial_state_dir, write_json, write_pickle
from .study import StudyTrial

DONE_FILE = "done.json"
PLAN_FILE = "plan.json"


def chunk_file(state_dir: Path, index: int) -> Path:
    return state_dir / f"chunk_{index:05d}.pkl"


def chunk_note(state_dir: Path, index: int) -> Path:
    """The chunk's small note (frames, failure), written after its result: a rerun reads
    these, not every kept result."""
    return state_dir / f"chunk_{index:05d}.json"


def _reporter(trial: str, index: int) -> Callable[[int], None] | None:
    """A function sending a chunk's frame count to the client's progress bar (None outside
    a Dask worker)."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return None
    return lambda frames: worker.log_event(PROGRESS_TOPIC, {"trial": trial, "chunk": index,
                                                            "frames": frames})


def run_chunk(trial: StudyTrial, chunk: Chunk, out_dir: str) -> dict[str, Any]:
    """Analyse a chunk and keep it (the chunk task); returns its frame count and failure."""
    result = analyze_chunk(trial, chunk, _reporter(trial.name, chunk.index))
    state = trial_state_dir(Path(out_dir), trial.name)
    write_pickle(chunk_file(state, chunk.index), result)
    note = {"chunk": chunk.index, "frames": result.tally.frames, "failure": result.failure}
    write_json(chunk_note(state, chunk.index), note)
    return note


def finish_trial(trial: StudyTrial, chunks: list[Chunk], fingerprint: str, out_dir: str,
                 *_chunks_done: Any) -> dict[str, Any]:
    """Stitch the trial's kept chunks, write its outputs into DIR/<name>/ (whole, by a
    rename) and keep its outcome (the finishing task); returns that outcome."""
    out = Path(out_dir)
    state = trial_state_dir(out, trial.name)
    results: list[ChunkResult] = []
    for chunk in chunks:
        result = read_pickle(chunk_file(state, chunk.index))
        if result is None:  # lost or damaged since: the next run analyses it again
            chunk_note(state, chunk.index).unlink(missing_ok=True)
            raise RuntimeError(f"{trial.name}: chunk {chunk.index}'s result is missing or "
                               "damaged; the next run analyses it again")
        results.append(result)
    tally, failure = stitch(results)
    first = results[0]
    warnings = list(first.warnings)
    outcome: dict[str, Any] = {"fingerprint": fingerprint, "name": trial.name,
                               "target": trial.target, "guidewire": trial.guidewire,
                               "status": "failed" if failure else "done", "error": failure,
                               "frames": tally.frames, "chunks": len(chunks),
                               "warnings": warnings, "metrics": {}}
    if tally.frames or failure is None:
        assert first.boundary_mm is not None
        staging = state / "out.partial"
        if staging.exists():
            shutil.rmtree(staging)
        staging.mkdir(parents=True)
        tally.write_csvs(staging)
        extra = decoding_extra(trial.input, first.declared_frames, tally.frames,
                               failure is not None, warnings.append)
        tally.write_results(staging, first.fps, extra, first.boundary_mm)
        replace_folder(staging, out / trial.name)
        outcome["metrics"] = trial_metrics(out / trial.name, trial.resultant)
    elif (out / trial.name).exists():  # not replaced: say that it is not this run's result
        outcome["error"] = (f"{failure} ({out / trial.name} still holds the outputs of an "
                            "earlier run with other inputs or settings)")
    write_json(state / DONE_FILE, outcome)
    return outcome

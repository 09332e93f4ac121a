"""A trial's frames in chunks: the plan, one chunk's analysis (a Dask task) and the stitching
of the chunks back into one trial.

A later chunk starts `warmup_frames` before its first frame: those frames are analysed (not
kept) so that its solver starts warm and its contact tracker knows the tracks, as in one pass.
Its contact ids are then mapped onto the previous chunk's by matching the contacts of the
warm-up frames, which both chunks analysed; contacts first seen after the border get the
next unused ids, in order of appearance, as one pass numbers them.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..analysis.run import TrialTally, analyzed_frames, prepare_trial
from ..analysis.video import VideoError
from ..errors import LumenForceError
from .study import StudyTrial

PROGRESS_TOPIC = "lumenforce-batch"
"""The Dask event topic chunks report their frames on ({"trial", "chunk", "frames"})."""
PROGRESS_EVERY = 10  # frames between progress events
MATCH_S_MM = 1.0  # a warm-up contact of two chunks is the same one within this arc length


@dataclass(frozen=True)
class Chunk:
    """Frames start..stop-1 (stop None: to the end), analysed from warm_start on."""

    index: int
    start: int
    stop: int | None
    warm_start: int

    @property
    def frames(self) -> int | None:
        return None if self.stop is None else self.stop - self.start


@dataclass
class ChunkResult:
    """One chunk's analysis: its frames' tally, the contact rows of its warm-up frames, the
    decoding state and the first error that ended it (then the trial ends there)."""

    chunk: Chunk
    tally: TrialTally
    warmup_contacts: list[dict[str, Any]] = field(default_factory=list)
    failure: str | None = None
    warnings: list[str] = field(default_factory=list)
    fps: float = 0.0
    declared_frames: int | None = None
    boundary_mm: np.ndarray | None = None


def plan_chunks(frame_count: int | None, chunk_frames: int, warmup_frames: int) -> list[Chunk]:
    """The chunks of a trial of frame_count frames (None: unknown, one chunk); the last one
    runs to the end of the frames, whatever their count turns out to be."""
    if frame_count is None or chunk_frames <= 0 or frame_count <= chunk_frames:
        return [Chunk(0, 0, None, 0)]
    starts = list(range(0, frame_count, chunk_frames))
    if frame_count - starts[-1] < chunk_frames // 4 and len(starts) > 1:
        starts.pop()  # no sliver of a chunk at the end: the last one takes it
    return [Chunk(k, a, starts[k + 1] if k + 1 < len(starts) else None,
                  max(0, a - warmup_frames)) for k, a in enumerate(starts)]


def analyze_chunk(trial: StudyTrial, chunk: Chunk, report: Any = None) -> ChunkResult:
    """Analyse one chunk of a trial (the Dask task); report(frames done) every few frames.
    Bad input ends it with `failure` set; the frames before stay in its tally."""
    warnings: list[str] = []
    result = ChunkResult(chunk, TrialTally(), warnings=warnings)
    try:
        setup = prepare_trial(trial.input, trial.load_config(), trial.fps,
                              warnings.append if chunk.index == 0 else lambda _m: None)
    except LumenForceError as exc:
        result.failure = str(exc)
        return result
    result.fps, result.declared_frames = setup.frames.fps, setup.frames.frame_count
    result.boundary_mm = setup.analyzer.boundary_mm
    warm = TrialTally()
    try:
        for _gray, frame in analyzed_frames(setup, chunk.warm_start, chunk.stop):
            if frame.index < chunk.start:
                warm.add(frame)
                continue
            result.tally.add(frame)
            if report is not None and result.tally.frames % PROGRESS_EVERY == 0:
                report(result.tally.frames)
    except (LumenForceError, VideoError) as exc:
        result.failure = str(exc)
    result.warmup_contacts = warm.contact_rows
    if report is not None:
        report(result.tally.frames)
    return result


def _warmup_votes(warmup: list[dict[str, Any]], earlier: dict[int, list[dict[str, Any]]]
                  ) -> Counter[tuple[int, int]]:
    """(local id, earlier id) pairs of the same contact in the warm-up frames."""
    votes: Counter[tuple[int, int]] = Counter()
    by_frame: dict[int, list[dict[str, Any]]] = {}
    for row in warmup:
        by_frame.setdefault(int(row["frame"]), []).append(row)
    for frame, rows in by_frame.items():
        known = list(earlier.get(frame, []))
        for row in rows:
            if not known:
                break
            gaps = [abs(float(row["s_mm"]) - float(k["s_mm"])) for k in known]
            best = int(np.argmin(gaps))
            if gaps[best] <= MATCH_S_MM:
                votes[(int(row["contact_id"]), int(known.pop(best)["contact_id"]))] += 1
    return votes


def stitch(results: list[ChunkResult]) -> tuple[TrialTally, str | None]:
    """The chunks as one trial: frames in order with contact ids continued across borders,
    up to the first chunk that failed; returns (tally, that failure or None)."""
    whole = TrialTally()
    next_id = 1
    for result in sorted(results, key=lambda r: r.chunk.index):
        tally = result.tally
        if whole.frames and result.warmup_contacts:
            first = result.chunk.warm_start
            earlier: dict[int, list[dict[str, Any]]] = {}
            for row in whole.contact_rows:
                if int(row["frame"]) >= first:
                    earlier.setdefault(int(row["frame"]), []).append(row)
            votes = _warmup_votes(result.warmup_contacts, earlier)
        else:
            votes = Counter()
        mapping: dict[int, int] = {}
        taken: set[int] = set()
        for (local, known), _n in votes.most_common():
            if local not in mapping and known not in taken:
                mapping[local] = known
                taken.add(known)
        rows = []
        for row in tally.contact_rows:
            local = int(row["contact_id"])
            if local not in mapping:
                mapping[local] = next_id
                next_id += 1
            rows.append({**row, "contact_id": mapping[local]})
        part = TrialTally(tally.frame_rows, rows, tally.per_frame, tally.statuses)
        whole.extend(part)  # every id is an earlier one or was just given: next_id is free
        if result.failure is not None:
            return whole, result.failure
        expected = result.chunk.frames
        if expected is not None and tally.frames < expected:
            break  # the frames ended early (a video declaring more than it holds)
    return whole, None

"""The batch's progress on the console: frames analysed (with rate and time left) and trials
finished. Chunk counts come from the workers' events, so a retried chunk starts again."""

from __future__ import annotations

import threading
from types import TracebackType

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


class BatchProgress:
    """Two bars: frames (kept ones counted at the start) and trials."""

    def __init__(self, trials: int, frames_total: int | None, frames_kept: int,
                 show: bool = True) -> None:
        self._progress = Progress(TextColumn("{task.description:>7}"), BarColumn(),
                                  MofNCompleteColumn(), TextColumn("{task.fields[rate]}"),
                                  TimeElapsedColumn(), TimeRemainingColumn(), disable=not show)
        self._frames = self._progress.add_task("frames", total=frames_total,
                                               completed=frames_kept, rate="")
        self._trials = self._progress.add_task("trials", total=trials, rate="")
        self._kept = frames_kept
        self._chunks: dict[tuple[str, int], int] = {}
        self._lock = threading.Lock()

    def chunk_frames(self, chunk: tuple[str, int], frames: int) -> None:
        """A chunk's frames done so far (called from the client's event thread)."""
        with self._lock:
            self._chunks[chunk] = int(frames)
            done = self._kept + sum(self._chunks.values())
        task = self._progress.tasks[self._frames]
        elapsed = task.elapsed or 0.0
        rate = f"{(done - self._kept) / elapsed:.1f} frames/s" if elapsed > 0 else ""
        self._progress.update(self._frames, completed=done, rate=rate)

    def trial_done(self) -> None:
        self._progress.advance(self._trials)

    def __enter__(self) -> BatchProgress:
        self._progress.start()
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._progress.stop()

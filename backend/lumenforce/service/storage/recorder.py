"""Recorder: buffers the rows of the recording trial and commits them from a background thread.

Adds are cheap and thread-safe (the analysis worker and the device threads call them); every
``flush_s`` the thread commits everything pending in ONE transaction, so data is on disk at
least once a second with the default 0.5 s. When a commit fails the rows stay queued, in
order, the error is counted and shown by `health()`, and the next commit retries. Rows of a
trial that no longer exists (deleted while its last rows were queued) are discarded and
counted as ``orphaned``.

The queue is bounded (``max_pending_rows``, default 500,000: about 40 minutes of a recording
trial; a few hundred MB). When the database stays unavailable that long, rows are dropped by
a stated policy, the least important first: the oldest queued F/T samples, then the oldest
robot samples, then the oldest frames with their contacts. Drops are counted per kind in
`health()` (the service raises its storage alarm). A trial stopped while the database fails
is stopped by the same commit as its last rows (`stop_trial_when_committed`).
"""

from __future__ import annotations

import numbers
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Engine, Table, insert, select, update
from sqlalchemy.exc import IntegrityError

from lumenforce.values import finite_or_none

from .errors import StorageError
from .models import (
    Base,
    ContactRecord,
    FrameRecord,
    ImageRecord,
    ResultantRecord,
    RobotRecord,
    Trial,
)

_KINDS: dict[str, type[Base]] = {"frames": FrameRecord, "contacts": ContactRecord,
                                 "resultants": ResultantRecord, "robot": RobotRecord,
                                 "images": ImageRecord}


def _columns(model: type[Base]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(all data columns, the required ones) of a row table, without id and trial_id."""
    table = model.__table__
    assert isinstance(table, Table)
    cols = [c for c in table.columns if c.name not in ("id", "trial_id")]
    return tuple(c.name for c in cols), tuple(c.name for c in cols if not c.nullable)


_COLUMNS = {kind: _columns(model) for kind, model in _KINDS.items()}
_DROP_ORDER = ("images", "resultants", "robot", "frames")  # the least important first (frames
# take their contacts with them)
MAX_PENDING_IMAGES = 600  # replay images (~20-60 kB each) queued at most: 2 min at 5 Hz


def _cell(value: Any) -> Any:
    """Plain Python values for the driver: numpy scalars unwrapped, NaN and inf -> NULL."""
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return finite_or_none(float(value))
    return str(value)


def _row(kind: str, trial_id: int, values: Mapping[str, Any],
         defaults: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The row to insert: the table's columns taken from ``values`` (others ignored, e.g. a
    contact's point_px), then ``defaults``; StorageError if a required one is missing."""
    columns, required = _COLUMNS[kind]
    row: dict[str, Any] = {"trial_id": int(trial_id)}
    for name in columns:
        value = values.get(name)
        if value is None and defaults is not None:
            value = defaults.get(name)
        row[name] = _cell(value)
    missing = [name for name in required if row[name] is None]
    if missing:
        raise StorageError(f"trial {trial_id}: {kind} row without {', '.join(missing)}")
    return row


class Recorder:
    """Background committer of recorded rows (see the module docstring).

    ``add_frame(trial_id, frame_row, contacts)``: frame_row with FRAME_COLUMNS plus
    deflection_mm, sum_fx_N, sum_fy_N, latency_ms (frame, t_s, status required); contacts the
    frame's contact dicts (CONTACT_COLUMNS; frame and t_s default to the frame's).
    ``add_resultant(trial_id, row)``: RESULTANT_COLUMNS. ``add_robot(trial_id, row)``:
    ROBOT_COLUMNS and state. Unknown keys are ignored; NaN is stored as NULL. clock: the
    monotonic seconds the ages in `health()` are measured with.
    """

    def __init__(self, engine: Engine, flush_s: float = 0.5,
                 clock: Callable[[], float] = time.monotonic,
                 max_pending_rows: int = 500_000) -> None:
        if not flush_s > 0:
            raise ValueError(f"flush_s: {flush_s} is not a positive number of seconds")
        if max_pending_rows < 10:
            raise ValueError(f"max_pending_rows: {max_pending_rows} must be >= 10")
        self.engine, self.flush_s, self._clock = engine, float(flush_s), clock
        self.max_pending_rows = int(max_pending_rows)
        self._dropped = dict.fromkeys(_KINDS, 0)
        self._stops: list[tuple[int, datetime]] = []  # trials to mark stopped with the rows
        self._pending: dict[str, list[dict[str, Any]]] = {k: [] for k in _KINDS}
        self._oldest: float | None = None  # monotonic time of the oldest pending row
        self._oldest_batch: float | None = None  # the same for the batch being committed
        self._lock = threading.Lock()  # guards _pending and the counters
        self._commit_lock = threading.Lock()  # one commit at a time keeps the order
        self._stop = threading.Event()
        self._errors = 0
        self._failing = False  # the last commit attempt failed
        self._last_error: str | None = None
        self._last_commit: float | None = None
        self._committed = 0
        self._orphaned = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="lumenforce-recorder",
                                        daemon=True)
        self._thread.start()

    # -- adds (any thread) ---------------------------------------------------------------
    def _queue(self, rows: dict[str, list[dict[str, Any]]]) -> None:
        with self._lock:
            if self._closed:
                raise StorageError("recorder is closed; rows can no longer be recorded")
            for kind, items in rows.items():
                self._pending[kind].extend(items)
            if self._oldest is None:
                self._oldest = self._clock()
            self._bound()

    def _bound(self) -> None:
        """Drop rows by the policy of the module docstring until the queue fits, with 1 % of
        slack so that a full queue is not trimmed on every add (caller holds _lock)."""
        excess = sum(len(rows) for rows in self._pending.values()) - self.max_pending_rows
        if excess <= 0:
            return
        excess += self.max_pending_rows // 100
        for kind in _DROP_ORDER:
            rows = self._pending[kind]
            if excess <= 0 or not rows:
                continue
            if kind != "frames":
                n = min(excess, len(rows))
                del rows[:n]
                self._dropped[kind] += n
                excess -= n
                continue
            n = min(excess, len(rows))
            gone = {(f["trial_id"], f["frame"]) for f in rows[:n]}
            del rows[:n]
            contacts = self._pending["contacts"]
            kept = [c for c in contacts if (c["trial_id"], c["frame"]) not in gone]
            self._pending["contacts"] = kept
            self._dropped["frames"] += n
            self._dropped["contacts"] += len(contacts) - len(kept)
            excess -= n + len(contacts) - len(kept)

    def stop_trial_when_committed(self, trial_id: int) -> None:
        """Mark the trial stopped (now) in the same transaction as the next commit of the
        queued rows: for a stop while the database fails."""
        with self._lock:
            self._stops.append((int(trial_id), datetime.now(UTC)))

    def add_frame(self, trial_id: int, frame_row: Mapping[str, Any],
                  contacts: Iterable[Mapping[str, Any]] = ()) -> None:
        """Queue one frame and its contacts."""
        frame = _row("frames", trial_id, frame_row)
        defaults = {"frame": frame["frame"], "t_s": frame["t_s"]}
        rows = [_row("contacts", trial_id, c, defaults) for c in contacts]
        self._queue({"frames": [frame], "contacts": rows})

    def add_resultant(self, trial_id: int, row: Mapping[str, Any]) -> None:
        """Queue one F/T sample."""
        self._queue({"resultants": [_row("resultants", trial_id, row)]})

    def add_robot(self, trial_id: int, row: Mapping[str, Any]) -> None:
        """Queue one robot telemetry sample."""
        self._queue({"robot": [_row("robot", trial_id, row)]})

    def add_image(self, trial_id: int, frame: int, message_json: str) -> None:
        """Queue one replay image (the "image" message's JSON of that frame); beyond
        MAX_PENDING_IMAGES queued (a database down for minutes) the oldest are dropped
        first, counted in health."""
        self._queue({"images": [_row("images", trial_id, {"frame": frame,
                                                          "message_json": message_json})]})
        with self._lock:
            images = self._pending["images"]
            excess = len(images) - MAX_PENDING_IMAGES
            if excess > 0:
                del images[:excess]
                self._dropped["images"] += excess

    # -- commits -------------------------------------------------------------------------
    def _take(self) -> dict[str, list[dict[str, Any]]]:
        with self._lock:
            batch, self._pending = self._pending, {k: [] for k in _KINDS}
            self._oldest_batch, self._oldest = self._oldest, None
            return batch

    def _requeue(self, batch: dict[str, list[dict[str, Any]]]) -> None:
        """Put a failed batch back in front of what arrived meanwhile."""
        with self._lock:
            for kind in _KINDS:
                self._pending[kind][:0] = batch[kind]
            if any(batch.values()):
                self._oldest = self._oldest_batch

    def _drop_orphans(self, batch: dict[str, list[dict[str, Any]]]) -> int:
        """Remove the rows of trials that do not exist; returns how many were removed."""
        ids = {r["trial_id"] for rows in batch.values() for r in rows}
        with self.engine.connect() as connection:
            known = set(connection.scalars(select(Trial.id).where(Trial.id.in_(ids))))
        removed = 0
        for kind, rows in batch.items():
            kept = [r for r in rows if r["trial_id"] in known]
            removed += len(rows) - len(kept)
            batch[kind] = kept
        return removed

    def _commit(self) -> int:
        """Commit everything pending in one transaction; returns the rows committed. On
        failure the rows are requeued and StorageError raised."""
        with self._commit_lock:
            batch = self._take()
            n = sum(len(rows) for rows in batch.values())
            if n == 0 and not self._stops:
                return 0
            try:
                try:
                    self._insert(batch)
                except IntegrityError:
                    # a trial deleted while its rows were queued: drop those, retry the rest
                    orphans = self._drop_orphans(batch)
                    if not orphans:
                        raise
                    with self._lock:
                        self._orphaned += orphans
                    n -= orphans
                    self._insert(batch)
            except Exception as exc:  # whatever failed, the rows go back in the queue
                self._requeue(batch)
                message = (f"recorder: commit of {n} rows failed, they stay queued "
                           f"({type(exc).__name__}: {exc})")
                with self._lock:
                    self._errors += 1
                    self._failing = True
                    self._last_error = message.splitlines()[0][:500]
                raise StorageError(message) from None
            with self._lock:
                self._committed += n
                self._failing = False
                self._last_commit = self._clock()
            return n

    def _insert(self, batch: dict[str, list[dict[str, Any]]]) -> None:
        with self._lock:
            stops = list(self._stops)
        with self.engine.begin() as connection:
            for kind, rows in batch.items():
                if rows:
                    connection.execute(insert(_KINDS[kind]), rows)
            for trial_id, at in stops:
                connection.execute(update(Trial).where(Trial.id == trial_id,
                                                       Trial.status == "recording")
                                   .values(status="stopped", stopped_at=at))
        if stops:
            with self._lock:
                self._stops = [s for s in self._stops if s not in stops]

    def _run(self) -> None:
        while not self._stop.wait(self.flush_s):
            try:
                self._commit()
            except StorageError:
                pass  # counted in health(); the rows stay queued for the next round
            except Exception as exc:  # never let the committer die silently
                with self._lock:
                    self._errors += 1
                    self._last_error = f"recorder: {type(exc).__name__}: {exc}"[:500]

    def flush(self) -> int:
        """Commit everything queued now (synchronously); returns the rows committed.
        StorageError if the commit fails (the rows stay queued)."""
        return self._commit()

    def close(self) -> None:
        """Stop the thread and commit what is left; StorageError if that fails (naming how
        many rows are still queued)."""
        with self._lock:
            self._closed = True
        self._stop.set()
        self._thread.join()
        self._commit()

    def health(self) -> dict[str, Any]:
        """ok (the thread runs and the last commit attempt succeeded), pending rows, seconds
        since the last successful commit (None: none yet), age of the oldest uncommitted row
        (0 when none; above ~1 s data is at risk), commit errors so far, the last error, rows
        committed, orphaned rows discarded, rows dropped per kind by the queue bound, and the
        trials whose stop waits for the database."""
        now = self._clock()
        with self._lock:
            pending = sum(len(rows) for rows in self._pending.values())
            running = self._thread.is_alive()
            return {"ok": running and not self._failing, "pending": pending,
                    "last_commit_age_s": None if self._last_commit is None
                    else now - self._last_commit,
                    "oldest_pending_age_s": 0.0 if self._oldest is None else now - self._oldest,
                    "errors": self._errors, "last_error": self._last_error,
                    "committed": self._committed, "orphaned": self._orphaned,
                    "dropped": dict(self._dropped), "max_pending_rows": self.max_pending_rows,
                    "pending_stops": [trial_id for trial_id, _ in self._stops],
                    "running": running}

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

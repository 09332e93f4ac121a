"""Recorder: commits on its own at least every flush_s, thread-safe adds, rows never dropped
when commits fail (they are committed once the database works again), health reporting."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import Engine, func, select

from lumenforce.service.storage import (
    Recorder,
    StorageError,
    TrialStore,
    make_engine,
    upgrade,
)
from lumenforce.service.storage.models import ContactRecord, FrameRecord, ResultantRecord


def _count(engine: Engine, model: type) -> int:
    with engine.connect() as connection:
        return int(connection.scalar(select(func.count()).select_from(model)) or 0)


def test_commits_without_flush_within_a_second(engine: Engine) -> None:
    trial = TrialStore(engine).create_trial("RCCA")
    recorder = Recorder(engine, flush_s=0.2)
    try:
        recorder.add_frame(trial.id, {"frame": 0, "t_s": 0.0, "status": "ok"})
        added = time.monotonic()
        while _count(engine, FrameRecord) == 0:
            assert time.monotonic() - added < 10.0, "not committed by the background thread"
            time.sleep(0.02)  # polling with a deadline
        health = recorder.health()
        assert health["pending"] == 0 and health["errors"] == 0 and health["ok"]
        assert health["committed"] == 1 and health["last_commit_age_s"] < 1.0
    finally:
        recorder.close()


def test_threads_add_concurrently(engine: Engine) -> None:
    trial = TrialStore(engine).create_trial("RSA")
    recorder = Recorder(engine, flush_s=0.05)
    per_thread, threads = 300, 4

    def work(k: int) -> None:
        for i in range(per_thread):
            if k == 0:
                recorder.add_frame(trial.id, {"frame": i, "t_s": i * 0.01, "status": "ok"},
                                   [{"contact_id": 0}, {"contact_id": 1}])
            else:
                recorder.add_resultant(trial.id, {"t_s": i * 0.01 + k, "fx_N": float(k)})

    workers = [threading.Thread(target=work, args=(k,)) for k in range(threads)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    recorder.close()
    assert _count(engine, FrameRecord) == per_thread
    assert _count(engine, ContactRecord) == 2 * per_thread
    assert _count(engine, ResultantRecord) == (threads - 1) * per_thread
    with engine.connect() as connection:  # frames in the order they were added
        frames = list(connection.scalars(select(FrameRecord.frame).order_by(FrameRecord.id)))
    assert frames == list(range(per_thread))


def _wait_until(condition, what: str, timeout_s: float = 10.0) -> None:
    """Poll condition() until it holds; fail naming what did not happen by the deadline."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what} within {timeout_s} s"
        time.sleep(0.01)  # polling with a deadline


def test_failed_commits_keep_the_rows(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'broken.sqlite'}")
    upgrade(engine)
    trial = TrialStore(engine).create_trial("LCCA")
    with engine.begin() as connection:  # the frames table goes missing: every commit fails
        connection.exec_driver_sql("ALTER TABLE frames RENAME TO frames_away")
    now = [1000.0]
    recorder = Recorder(engine, flush_s=0.05, clock=lambda: now[0])
    try:
        for i in range(10):
            recorder.add_frame(trial.id, {"frame": i, "t_s": i / 30, "status": "ok"},
                               [{"contact_id": 0, "f_N": 0.1}])
        with pytest.raises(StorageError, match="commit of 20 rows failed, they stay queued"):
            recorder.flush()
        failed_once = recorder.health()["errors"]
        _wait_until(lambda: recorder.health()["errors"] > failed_once,
                    "the background thread failed too")
        now[0] += 0.7
        health = recorder.health()
        assert health["pending"] == 20 and not health["ok"]
        assert "no such table" in health["last_error"]
        assert health["oldest_pending_age_s"] == pytest.approx(0.7)
        assert health["committed"] == 0 and health["orphaned"] == 0
        with engine.begin() as connection:  # the table is back
            connection.exec_driver_sql("ALTER TABLE frames_away RENAME TO frames")
        recorder.add_frame(trial.id, {"frame": 10, "t_s": 10 / 30, "status": "ok"})
        _wait_until(lambda: recorder.health()["committed"] == 21, "the queued rows committed")
        health = recorder.health()
        assert health["ok"] and health["pending"] == 0 and health["orphaned"] == 0
        assert health["oldest_pending_age_s"] == 0.0
    finally:
        recorder.close()
    with engine.connect() as connection:
        frames = list(connection.scalars(select(FrameRecord.frame).order_by(FrameRecord.id)))
    assert frames == list(range(11))
    assert _count(engine, ContactRecord) == 10
    engine.dispose()


def test_rows_of_a_deleted_trial_are_discarded_not_blocking(engine: Engine) -> None:
    store = TrialStore(engine)
    alive = store.create_trial("RCCA")
    recorder = Recorder(engine, flush_s=10)
    try:
        recorder.add_frame(alive.id, {"frame": 0, "t_s": 0.0, "status": "ok"})
        recorder.add_resultant(alive.id + 100, {"t_s": 0.0})
        assert recorder.flush() == 1
        health = recorder.health()
        assert (health["orphaned"], health["pending"], health["errors"]) == (1, 0, 0)
    finally:
        recorder.close()
    assert _count(engine, FrameRecord) == 1 and _count(engine, ResultantRecord) == 0


def test_values_cleaned_and_bad_rows_refused(engine: Engine) -> None:
    trial = TrialStore(engine).create_trial("LSA")
    with Recorder(engine) as recorder:
        recorder.add_frame(trial.id, {"frame": np.int64(4), "t_s": np.float64(0.5),
                                      "status": "ok", "max_f_N": np.nan,
                                      "length_mm": np.float32(12.5), "n_contacts": np.int32(0)})
        with pytest.raises(StorageError, match=f"trial {trial.id}: frames row without status"):
            recorder.add_frame(trial.id, {"frame": 5, "t_s": 0.6})
        with pytest.raises(StorageError, match="resultants row without t_s"):
            recorder.add_resultant(trial.id, {"fx_N": 1.0})
    with engine.connect() as connection:
        row = connection.execute(select(FrameRecord.frame, FrameRecord.t_s, FrameRecord.max_f_N,
                                        FrameRecord.length_mm, FrameRecord.n_contacts)).one()
    assert tuple(row) == (4, 0.5, None, 12.5, 0)
    with pytest.raises(StorageError, match="recorder is closed"):
        recorder.add_robot(trial.id, {"t_s": 1.0})

"""TrialStore: the trial state machine, one recording at a time, deletes cascade, interrupted
trials after a crash, and errors that name the trial and the problem."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest
from sqlalchemy import Engine, func, select, update
from sqlalchemy.exc import IntegrityError

from lumenforce.service.storage import (
    Recorder,
    TrialNotFound,
    TrialStateError,
    TrialStore,
    TrialValueError,
)
from lumenforce.service.storage.models import (
    ContactRecord,
    FrameRecord,
    ResultantRecord,
    RobotRecord,
    Trial,
)


def _utc(text: str | None) -> datetime:
    assert text is not None
    value = datetime.fromisoformat(text)
    assert value.utcoffset() == timedelta(0)
    return value


def test_create_list_get(engine: Engine) -> None:
    store = TrialStore(engine)
    before = datetime.now(UTC)
    a = store.create_trial("RCCA", guidewire="stiff-035", operator="ana", notes="first")
    b = store.create_trial("lsa")  # any case, stored canonical
    assert (a.target, a.guidewire, a.operator, a.notes, a.status, a.frames) == (
        "RCCA", "stiff-035", "ana", "first", "created", 0)
    assert b.target == "LSA" and b.id != a.id
    assert abs(_utc(a.created_at) - before) < timedelta(seconds=5)
    assert a.started_at is None and a.stopped_at is None
    assert [t.id for t in store.list_trials()] == [a.id, b.id]
    assert store.get_trial(a.id) == a


def test_bad_values_are_named(engine: Engine) -> None:
    store = TrialStore(engine)
    with pytest.raises(TrialValueError, match=r"target: 'aorta' is not one of RCCA, RSA"):
        store.create_trial("aorta")
    with pytest.raises(TrialValueError, match="operator: 201 characters, at most 200"):
        store.create_trial("RSA", operator="x" * 201)
    with pytest.raises(TrialValueError, match="notes: expected text, got int"):
        store.create_trial("RSA", notes=5)  # type: ignore[arg-type]
    assert store.list_trials() == []


def test_state_machine(engine: Engine) -> None:
    store = TrialStore(engine)
    trial = store.create_trial("RSA")
    with pytest.raises(TrialStateError, match=f"trial {trial.id} is created, not recording"):
        store.stop_trial(trial.id)
    started = store.start_trial(trial.id)
    assert started.status == "recording" and started.started_at is not None
    assert store.recording_trial() == started
    with pytest.raises(TrialStateError, match=f"trial {trial.id} is recording; stop it"):
        store.delete_trial(trial.id)
    stopped = store.stop_trial(trial.id)
    assert stopped.status == "stopped"
    assert _utc(stopped.stopped_at) >= _utc(stopped.started_at)
    assert store.recording_trial() is None
    with pytest.raises(TrialStateError, match=f"trial {trial.id} is stopped; only a created"):
        store.start_trial(trial.id)


def test_only_one_trial_records(engine: Engine) -> None:
    store = TrialStore(engine)
    first, second = store.create_trial("RCCA"), store.create_trial("LCCA")
    store.start_trial(first.id)
    with pytest.raises(TrialStateError,
                       match=f"trial {second.id} cannot start: trial {first.id} is recording"):
        store.start_trial(second.id)
    assert store.get_trial(second.id).status == "created"
    # the database refuses a second recording trial even behind the store's back
    with pytest.raises(IntegrityError), engine.begin() as connection:
        connection.execute(update(Trial).where(Trial.id == second.id)
                           .values(status="recording"))
    store.stop_trial(first.id)
    assert store.start_trial(second.id).status == "recording"


def test_unknown_ids(engine: Engine) -> None:
    store = TrialStore(engine)
    for action in (store.get_trial, store.start_trial, store.stop_trial, store.delete_trial,
                   store.summary):
        with pytest.raises(TrialNotFound, match="trial 41: no such trial"):
            action(41)
    with pytest.raises(TrialNotFound, match="trial 41"):
        store.csv_lines(41, "frames")


def test_delete_removes_all_rows(engine: Engine) -> None:
    store = TrialStore(engine)
    keep, gone = store.create_trial("RCCA"), store.create_trial("RSA")
    with Recorder(engine, flush_s=10) as recorder:
        for trial in (keep, gone):
            recorder.add_frame(trial.id, {"frame": 0, "t_s": 0.0, "status": "ok"},
                               [{"contact_id": 0, "f_N": 0.1}])
            recorder.add_resultant(trial.id, {"t_s": 0.0, "fx_N": 0.1})
            recorder.add_robot(trial.id, {"t_s": 0.0, "insertion_mm": 1.0, "state": "idle"})
    store.delete_trial(gone.id)
    assert [t.id for t in store.list_trials()] == [keep.id]
    with engine.connect() as connection:
        for model in (FrameRecord, ContactRecord, ResultantRecord, RobotRecord):
            ids = connection.execute(select(model.trial_id, func.count())
                                     .group_by(model.trial_id)).all()
            assert ids == [(keep.id, 1)], model.__name__


def test_mark_interrupted_keeps_data(engine: Engine) -> None:
    store = TrialStore(engine)
    done, crashed, fresh = (store.create_trial(t) for t in ("RCCA", "RSA", "LSA"))
    store.start_trial(done.id)
    store.stop_trial(done.id)
    store.start_trial(crashed.id)
    with Recorder(engine) as recorder:
        for i in range(3):
            recorder.add_frame(crashed.id, {"frame": i, "t_s": i / 30, "status": "ok"})
    assert store.mark_interrupted() == [crashed.id]
    info = store.get_trial(crashed.id)
    assert (info.status, info.frames) == ("interrupted", 3)
    assert [t.status for t in store.list_trials()] == ["stopped", "interrupted", "created"]
    assert store.mark_interrupted() == []
    assert store.start_trial(fresh.id).status == "recording"  # the slot is free again
    with pytest.raises(TrialStateError, match="is interrupted; only a created trial"):
        store.start_trial(crashed.id)


def test_frames_counted_per_trial(engine: Engine) -> None:
    store = TrialStore(engine)
    a, b = store.create_trial("RCCA"), store.create_trial("RSA")
    with Recorder(engine) as recorder:
        for i in range(5):
            recorder.add_frame(a.id, {"frame": i, "t_s": i * 0.1, "status": "ok"})
        recorder.add_frame(b.id, {"frame": 0, "t_s": 0.0, "status": "no_wire"})
    assert [(t.id, t.frames) for t in store.list_trials()] == [(a.id, 5), (b.id, 1)]
    assert store.get_trial(a.id).frames == 5


def test_rigs_on_one_database_record_side_by_side(engine: Engine) -> None:
    """One recording per rig: two rigs' services record at the same time, each starts and
    stops only its own trials, a restart marks only its own as interrupted, and lists and
    reports split by rig."""
    a, b = TrialStore(engine, rig="rig-a"), TrialStore(engine, rig="rig-b")
    ta, tb = a.create_trial("RCCA"), b.create_trial("LSA")
    assert (ta.rig, tb.rig) == ("rig-a", "rig-b")
    a.start_trial(ta.id)
    b.start_trial(tb.id)  # another rig records on
    assert a.recording_trial().id == ta.id and b.recording_trial().id == tb.id
    second = a.create_trial("RSA")
    with pytest.raises(TrialStateError, match=f"trial {ta.id} is recording on rig 'rig-a'"):
        a.start_trial(second.id)
    with pytest.raises(TrialStateError, match="belongs to rig 'rig-b'; this service is rig "
                                              "'rig-a' and cannot stop it"):
        a.stop_trial(tb.id)
    assert a.mark_interrupted() == [ta.id]  # rig-a restarted after a crash
    assert b.get_trial(tb.id).status == "recording"  # rig-b's recording is untouched
    b.stop_trial(tb.id)
    assert [t.id for t in a.list_trials("rig-b")] == [tb.id]
    assert [t.id for t in b.list_trials("rig-a")] == [ta.id, second.id]
    assert {t.id for t in a.list_trials()} == {ta.id, tb.id, second.id}
    assert a.rigs() == ["rig-a", "rig-b"]
    assert [r["target"] for r in a.report_by_target("rig-b")] == ["LSA"]
    assert [r["target"] for r in a.report_by_target("rig-a")] == ["RCCA"]  # interrupted counts
    # the database itself refuses a second recording of one rig (two processes of it racing)
    with pytest.raises(IntegrityError), engine.begin() as conn:
        conn.execute(update(Trial).where(Trial.id == second.id).values(status="recording"))
        conn.execute(update(Trial).where(Trial.id == ta.id).values(status="recording"))

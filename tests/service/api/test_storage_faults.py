"""Storage faults are honest: a stop while the database fails keeps the loop and the database
consistent (the stop commits with the last rows once it works again), health recovers, a full
disk is a 507 naming the cause, a download that fails half way is a 503 (never a truncated
200), and the recorder's queue is bounded with a stated drop order."""

from __future__ import annotations

import errno
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import func, select
from sqlalchemy.exc import OperationalError

from lumenforce.service.app import create_app
from lumenforce.service.storage import Recorder, TrialStore, make_engine, upgrade
from lumenforce.service.storage.models import (
    ContactRecord,
    FrameRecord,
    ResultantRecord,
    Trial,
)

from .conftest import Service, TestClient, make_runtime, wait_monitoring


def _wait(condition, what: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what} within {timeout_s} s"
        time.sleep(0.02)  # polling with a deadline


@pytest.fixture
def own_service(tmp_path: Path) -> Iterator[Service]:
    runtime = make_runtime(tmp_path)
    with TestClient(create_app(runtime, frontend_dir=None), raise_server_exceptions=False
                    ) as client:
        wait_monitoring(runtime)
        yield Service(client, runtime)


def _status(engine, trial_id: int) -> str:
    with engine.connect() as connection:
        return str(connection.scalar(select(Trial.status).where(Trial.id == trial_id)))


def _break(engine) -> None:
    with engine.begin() as connection:
        connection.exec_driver_sql("ALTER TABLE frames RENAME TO frames_away")


def _mend(engine) -> None:
    with engine.begin() as connection:
        connection.exec_driver_sql("ALTER TABLE frames_away RENAME TO frames")


def test_a_stop_while_the_database_fails_stays_consistent_and_health_recovers(own_service):
    runtime, client = own_service.runtime, own_service.client
    op = own_service.auth("operator")
    trial = client.post("/api/trials", json={"target": "LSA", "guidewire": "g",
                                             "operator": "o"}, headers=op).json()
    assert client.post(f"/api/trials/{trial['id']}/start", headers=op).status_code == 200
    _wait(lambda: runtime.recorder.health()["committed"] > 0, "rows committed")
    engine = runtime.store.engine
    _break(engine)
    _wait(lambda: not runtime.recorder.health()["ok"], "the failing commits noticed")
    stop = client.post(f"/api/trials/{trial['id']}/stop", headers=op)
    assert stop.status_code == 503, stop.text
    assert "recording stopped" in stop.json()["detail"] and "kept" in stop.json()["detail"]
    assert runtime.loop.recording_trial_id is None  # no more rows for it
    assert runtime.recorder.health()["pending_stops"] == [trial["id"]]
    health = client.get("/api/health", headers=op).json()
    assert health["status"] == "degraded"
    assert any(a["kind"] == "storage" and a["active"] for a in health["alarms"]) or \
        not health["recorder"]["ok"]
    # the database never said "stopped" before the rows were in
    assert _status(engine, trial["id"]) == "recording"
    _mend(engine)
    _wait(lambda: _status(engine, trial["id"]) == "stopped", "the queued stop committed")
    _wait(lambda: runtime.recorder.health()["pending"] == 0, "the queued rows committed")
    assert runtime.recorder.health()["pending_stops"] == []
    _wait(lambda: client.get("/api/health", headers=op).json()["status"] == "ok",
          "health back to ok")
    info = client.get(f"/api/trials/{trial['id']}", headers=op).json()
    assert info["status"] == "stopped" and info["frames"] > 0 and info["stopped_at"]


# the full disk and the broken download change nothing lasting: they share the module's
# service (tests/service/api/conftest.py); the database fault has a service of its own
def test_a_full_disk_on_upload_is_507_and_nothing_changes(service, monkeypatch):
    runtime, client = service.runtime, service.client
    op = service.auth("operator")
    before = client.get("/api/config/guidewire", headers=op).json()

    def full(self, data):
        raise OSError(errno.ENOSPC, "No space left on device", str(self))

    monkeypatch.setattr(Path, "write_bytes", full)
    answer = client.put("/api/config/guidewire", content=b"distance_from_tip_mm,ei_Nmm2\n0,5\n"
                        b"100,300\n", headers={**op, "content-type": "text/csv"})
    assert answer.status_code == 507, answer.text
    assert "disk is full" in answer.json()["detail"]
    assert client.get("/api/config/guidewire", headers=op).json() == before
    assert not list((runtime.data_dir / "guidewires").glob("*.upload"))


def test_a_download_that_fails_half_way_is_503_not_a_truncated_200(service, monkeypatch):
    from lumenforce.service.storage import store

    client, op = service.client, service.auth("operator")
    trial = client.post("/api/trials", json={"target": "RSA", "guidewire": "g",
                                             "operator": "o"}, headers=op).json()

    def broken(engine, trial_id, table, chunk_rows):
        yield "frame,t_s,status\n"
        yield "0,0.0,ok\n"
        raise OperationalError("SELECT ...", {}, Exception("database disk image is malformed"))

    monkeypatch.setattr(store, "iter_csv_lines", broken)
    answer = client.get(f"/api/trials/{trial['id']}/frames.csv",
                        headers=service.auth("researcher"))
    assert answer.status_code == 503, answer.text
    assert "malformed" in answer.json()["detail"] and "frames.csv" in answer.json()["detail"]


def test_the_recorder_queue_is_bounded_dropping_ft_then_robot_then_frames(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'db.sqlite'}")
    upgrade(engine)
    trial = TrialStore(engine).create_trial("LCCA")
    _break(engine)
    recorder = Recorder(engine, flush_s=3600, max_pending_rows=1000)
    try:
        for i in range(300):  # 600 rows: frames and their contacts
            recorder.add_frame(trial.id, {"frame": i, "t_s": i / 30, "status": "ok"},
                               [{"contact_id": 0, "f_N": 0.1}])
        for i in range(300):
            recorder.add_robot(trial.id, {"t_s": i / 20, "insertion_mm": 1.0 * i})
        for i in range(300):  # 1200 rows now: F/T goes first
            recorder.add_resultant(trial.id, {"t_s": i / 60, "fx_N": 0.0})
        health = recorder.health()
        assert health["pending"] <= 1000
        assert health["dropped"]["resultants"] > 0 and health["dropped"]["frames"] == 0
        for i in range(300, 600):  # 600 more frame rows: robot, then the oldest frames go
            recorder.add_frame(trial.id, {"frame": i, "t_s": i / 30, "status": "ok"},
                               [{"contact_id": 0, "f_N": 0.1}])
        health = recorder.health()
        assert health["pending"] <= 1000
        assert health["dropped"]["resultants"] == 300 and health["dropped"]["robot"] == 300
        assert health["dropped"]["frames"] > 0
        assert health["dropped"]["contacts"] == health["dropped"]["frames"]
        _mend(engine)
        recorder.flush()
    finally:
        recorder.close()
    with engine.connect() as connection:
        frames = list(connection.scalars(select(FrameRecord.frame).order_by(FrameRecord.id)))
        contacts = connection.scalar(select(func.count()).select_from(ContactRecord))
        ft = connection.scalar(select(func.count()).select_from(ResultantRecord))
    dropped = health["dropped"]["frames"]
    assert frames == list(range(dropped, 600))  # the oldest went, the rest in order
    assert contacts == len(frames) and ft == 0
    engine.dispose()

"""Paging of a trial's replay (GET /api/trials/{id}/replay?offset=&limit=): the pages put
together are the whole replay, the header comes with the first page, the database cuts the
pages (LIMIT/OFFSET, not a full load), and bad bounds or a missing trial are refused naming
the cause."""

from __future__ import annotations

import json
import math
import random
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, event

from lumenforce.service.auth import Role
from lumenforce.service.storage import (
    TrialNotFound,
    TrialStore,
    TrialValueError,
    make_engine,
    upgrade,
)
from lumenforce.service.storage.models import FrameRecord
from lumenforce.service.storage.store import REPLAY_PAGE_MAX

HEADER = ("trial", "images", "walls_mm", "cf_limit_N", "cf_map")
NO_TRIAL = 987654


# -- the store, on a trial with known frames ---------------------------------------------------

@pytest.fixture
def engine(tmp_path: Path) -> Iterator[Engine]:
    eng = make_engine(f"sqlite:///{tmp_path / 'trials.sqlite'}")
    upgrade(eng)
    yield eng
    eng.dispose()


def _synthetic(engine: Engine, n: int = 23) -> tuple[TrialStore, int, list[int]]:
    """A stopped trial of n frames written out of order, with runs of equal t_s (ordered by
    id, the order they were written, among themselves) and frames recorded before the
    messages were kept (no message). Also the frame numbers in the replay's order."""
    store = TrialStore(engine, "rig-a")
    trial = store.create_trial("RCCA", "stiff-035", "paging")
    store.start_trial(trial.id)
    rows = []
    for i in range(n):
        t_s = 10.0 + 0.1 * (i // 3)  # three frames a time stamp
        message = None if i % 5 == 4 else json.dumps(
            {"type": "frame", "frame": i, "t_s": t_s, "status": "ok", "max_f_N": 0.01 * i,
             "contacts": [{"id": 1, "f_N": 0.01 * i}], "centerline_mm": [[0, 0], [1, i]]})
        rows.append(FrameRecord(trial_id=trial.id, frame=i, t_s=t_s, status="ok",
                                max_f_N=0.01 * i, message_json=message))
    order = list(range(n))
    random.Random(3).shuffle(order)  # the time stamps are not in insertion order
    with engine.begin() as connection:
        for i in order:
            connection.execute(FrameRecord.__table__.insert().values(
                {c.name: getattr(rows[i], c.name) for c in FrameRecord.__table__.columns
                 if c.name != "id"}))
    store.stop_trial(trial.id)
    written = {frame: rank for rank, frame in enumerate(order)}
    return store, trial.id, sorted(range(n), key=lambda i: (rows[i].t_s, written[i]))


def _walk(get: Any, limit: int) -> list[dict[str, Any]]:
    """Every page from offset 0 on, following next_offset."""
    pages, offset = [], 0
    while offset is not None:
        page = get(offset, limit)
        assert page["offset"] == offset
        pages.append(page)
        offset = page["next_offset"]
        assert len(pages) <= 10_000, "next_offset does not reach the end"
    return pages


def test_store_pages_put_together_are_the_whole_replay(engine):
    store, trial_id, in_order = _synthetic(engine)
    whole = store.replay(trial_id)
    n = len(whole["frames"])
    assert n == whole["frames_total"] == 23 and whole["next_offset"] is None
    assert [f["frame"] for f in whole["frames"]] == in_order  # (t_s, id)
    for limit in (1, 3, 7, 22, 23, REPLAY_PAGE_MAX):
        pages = _walk(lambda o, m: store.replay(trial_id, offset=o, limit=m), limit)
        assert len(pages) == math.ceil(n / limit), limit
        assert [f for p in pages for f in p["frames"]] == whole["frames"], limit
        assert all(p["frames_total"] == n for p in pages)
        assert all(len(p["frames"]) == limit for p in pages[:-1])
        assert pages[-1]["next_offset"] is None
        # the header with the first page only, as in the whole answer
        assert {k: pages[0][k] for k in HEADER} == {k: whole[k] for k in HEADER}
        assert all(not set(HEADER) & set(p) for p in pages[1:])
    # without a limit: everything from the offset on
    assert store.replay(trial_id, offset=20)["frames"] == whole["frames"][20:]
    # legacy frames (no message kept) are there too, in their place
    assert whole["frames"][in_order.index(4)] == {
        "type": "frame", "frame": 4, "t_s": 10.1, "status": "ok", "max_f_N": 0.04,
        "contacts": []}


def test_store_past_the_end_is_an_empty_last_page(engine):
    store, trial_id, _ = _synthetic(engine, n=5)
    for offset in (5, 6, 10**9):
        page = store.replay(trial_id, offset=offset, limit=10)
        assert page["frames"] == [] and page["next_offset"] is None
        assert page["frames_total"] == 5
    empty = store.create_trial("LSA")
    first = store.replay(empty.id, offset=0, limit=10)
    assert first["frames"] == [] and first["frames_total"] == 0 and first["next_offset"] is None
    assert first["trial"]["id"] == empty.id


def test_store_cuts_the_page_in_sql(engine):
    """The page is a LIMIT/OFFSET query; pages after the first do not read the contacts or
    the images (the header's work)."""
    store, trial_id, _ = _synthetic(engine)
    statements: list[str] = []

    def seen(_conn: Any, _cursor: Any, statement: str, *_: Any) -> None:
        statements.append(" ".join(statement.split()))

    event.listen(engine, "before_cursor_execute", seen)
    try:
        store.replay(trial_id, offset=7, limit=5)
    finally:
        event.remove(engine, "before_cursor_execute", seen)
    frame_selects = [s for s in statements if "FROM frames" in s and "message_json" in s]
    assert len(frame_selects) == 1, statements
    assert "ORDER BY frames.t_s, frames.id LIMIT" in frame_selects[0]
    assert "OFFSET" in frame_selects[0]
    assert not [s for s in statements if "FROM contacts" in s or "FROM images" in s]


@pytest.mark.parametrize(("offset", "limit", "message"), [
    (-1, None, "replay offset must be an integer >= 0 (frames to skip), got -1"),
    (1.5, None, "replay offset must be an integer >= 0 (frames to skip), got 1.5"),
    (True, None, "replay offset must be an integer >= 0"),
    (0, 0, f"replay limit must be an integer in 1..{REPLAY_PAGE_MAX} (frames a page), got 0"),
    (0, REPLAY_PAGE_MAX + 1, f"replay limit must be an integer in 1..{REPLAY_PAGE_MAX}"),
    (0, "10", "replay limit must be an integer in 1..2000 (frames a page), got '10'"),
])
def test_store_refuses_bad_bounds_naming_them(engine, offset, limit, message):
    store, trial_id, _ = _synthetic(engine, n=3)
    with pytest.raises(TrialValueError) as refused:
        store.replay(trial_id, offset=offset, limit=limit)
    assert f"trial {trial_id}: {message}" in str(refused.value)


def test_store_names_a_missing_trial_on_every_page(engine):
    store, _, _ = _synthetic(engine, n=3)
    for offset in (0, 5):
        with pytest.raises(TrialNotFound, match=f"trial {NO_TRIAL}: no such trial"):
            store.replay(NO_TRIAL, offset=offset, limit=10)


# -- the route, on a trial recorded on the twin -----------------------------------------------

@pytest.fixture(scope="module")
def recorded(service) -> dict[str, Any]:
    """A stopped trial of at least 20 frames (15 FPS twin: ~1.5 s)."""
    client, op = service.client, service.auth(Role.operator)
    trial = client.post("/api/trials", json={"target": "LCCA", "guidewire": "stiff-035",
                                             "operator": "paging"}, headers=op).json()
    assert client.post(f"/api/trials/{trial['id']}/start", headers=op).status_code == 200
    deadline = time.monotonic() + 60.0
    while client.get(f"/api/trials/{trial['id']}", headers=op).json()["frames"] < 20:
        assert time.monotonic() < deadline, "fewer than 20 frames recorded in 60 s"
        time.sleep(0.1)  # polling with a deadline
    stopped = client.post(f"/api/trials/{trial['id']}/stop", headers=op)
    assert stopped.status_code == 200, stopped.text
    return stopped.json()


def _get(service, trial_id: int, **params: Any) -> Any:
    return service.client.get(f"/api/trials/{trial_id}/replay", params=params,
                              headers=service.auth(Role.viewer))


def test_the_unpaged_answer_is_the_whole_trial_as_before(service, recorded):
    response = _get(service, recorded["id"])
    assert response.status_code == 200, response.text
    whole = response.json()
    assert len(whole["frames"]) == whole["frames_total"] == recorded["frames"] >= 20
    assert whole["offset"] == 0 and whole["next_offset"] is None
    assert whole["trial_id"] == recorded["id"] == whole["trial"]["id"]
    assert whole["walls_mm"] and whole["cf_limit_N"] > 0 and "cf_map" in whole
    assert all(f["type"] == "frame" and f["recording_trial"] == recorded["id"]
               for f in whole["frames"])


@pytest.mark.parametrize("limit", [1, 6, 2000])
def test_pages_put_together_are_the_unpaged_answer(service, recorded, limit):
    whole = _get(service, recorded["id"]).json()

    def page(offset: int, size: int) -> dict[str, Any]:
        response = _get(service, recorded["id"], offset=offset, limit=size)
        assert response.status_code == 200, response.text
        return response.json()

    pages = _walk(page, limit)
    n = len(whole["frames"])
    assert len(pages) == math.ceil(n / limit)
    assert [f for p in pages for f in p["frames"]] == whole["frames"]
    assert [p["next_offset"] for p in pages] == [
        *(limit * (i + 1) for i in range(len(pages) - 1)), None]
    assert all(p["frames_total"] == n and p["trial_id"] == recorded["id"] for p in pages)
    assert {k: pages[0][k] for k in HEADER} == {k: whole[k] for k in HEADER}
    assert all(not set(HEADER) & set(p) for p in pages[1:])


def test_an_offset_past_the_end_is_an_empty_page(service, recorded):
    page = _get(service, recorded["id"], offset=recorded["frames"] + 5, limit=10).json()
    assert page["frames"] == [] and page["next_offset"] is None
    assert page["frames_total"] == recorded["frames"]


@pytest.mark.parametrize(("params", "names"), [
    ({"offset": -1}, ("query.offset", "greater than or equal to 0", "-1")),
    ({"offset": "1.5"}, ("query.offset", "integer", "1.5")),
    ({"offset": "first"}, ("query.offset", "integer", "first")),
    ({"offset": 2**62 + 1}, ("query.offset", "less than or equal to")),
    ({"limit": 0}, ("query.limit", "greater than or equal to 1", "0")),
    ({"limit": REPLAY_PAGE_MAX + 1}, ("query.limit", f"less than or equal to {REPLAY_PAGE_MAX}",
                                      str(REPLAY_PAGE_MAX + 1))),
    ({"offset": 0, "limit": "many"}, ("query.limit", "integer", "many")),
])
def test_bad_bounds_are_422_naming_the_parameter(service, recorded, params, names):
    response = _get(service, recorded["id"], **params)
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    for part in names:
        assert part in detail, (part, detail)


@pytest.mark.parametrize("params", [{}, {"offset": 0, "limit": 10}, {"offset": 10, "limit": 5}])
def test_a_missing_trial_is_404(service, params):
    response = _get(service, NO_TRIAL, **params)
    assert response.status_code == 404, response.text
    assert response.json()["detail"] == f"trial {NO_TRIAL}: no such trial"

"""The dashboard's trial list in Chromium: two rigs' trials on one database (the rig column,
this service's rig marked, the rig filter narrowing the list and the report by target), and a
replay longer than one page loaded page by page (tests/frontend/conftest.py starts the
service and the browser)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any
from urllib.parse import parse_qs, urlsplit

import pytest

from lumenforce.service.storage import TrialStore, make_engine

from .conftest import Service, open_replay

pytestmark = pytest.mark.browser

OTHER_RIG = "bench-b"  # a second rig's service sharing the database


def _row(page: Any, trial_id: int) -> Any:
    return page.locator(f'[data-testid="trial-row"][data-trial-id="{trial_id}"]')


def _shown_rigs(page: Any) -> dict[int, str]:
    """Trial id -> the rig its row shows, of every row in the list."""
    shown = page.evaluate("""() => Object.fromEntries(
      [...document.querySelectorAll('[data-testid="trial-row"]')].map((tr) => [
        tr.dataset.trialId, tr.querySelector('[data-testid="trial-rig"]').textContent]))""")
    return {int(k): v for k, v in shown.items()}


def _wait_rows(page: Any, want: Any, what: str, timeout_s: float = 15.0) -> dict[int, str]:
    """Until want(rows shown) holds; the rows."""
    deadline = time.monotonic() + timeout_s
    while not want(rows := _shown_rigs(page)):
        assert time.monotonic() < deadline, f"{what}: the list shows {rows}"
        page.wait_for_timeout(50)  # polling with a deadline
    return rows


def _report(page: Any, rig: str, timeout_s: float = 15.0) -> dict[str, list[int]]:
    """Target -> trial ids of the report by target once it is the one of `rig` ("" all)."""
    table = page.get_by_test_id("report-by-target")
    page.wait_for_function(
        "(rig) => document.querySelector('[data-testid=\"report-by-target\"]')"
        ".dataset.rig === rig", arg=rig, timeout=timeout_s * 1000)
    rows = table.locator("tr[data-target]")
    out = {}
    for i in range(rows.count()):
        row = rows.nth(i)
        title = row.locator("td").nth(1).get_attribute("title") or ""
        out[row.get_attribute("data-target")] = [int(x) for x in
                                                 title.removeprefix("trials ").split(", ") if x]
    return out


@pytest.fixture
def two_rigs(service: Service) -> Iterator[dict[str, Any]]:
    """On the service's own database: two trials of its rig (one stopped, one created) and
    two of another rig (the same), each rig's through a TrialStore of that rig; deleted at
    the end."""
    database = service.log.parent / "data" / "lumenforce.sqlite"  # conftest's data_dir
    assert database.is_file(), f"the service's database is not at {database}"
    engine = make_engine(f"sqlite:///{database}")
    op = service.api("operator")
    probe = op.post("/api/trials", json={"target": "RSA", "guidewire": "stiff-035",
                                         "operator": "rig probe"}).json()
    assert op.delete(f"/api/trials/{probe['id']}").status_code == 204
    here_rig = probe["rig"]  # the rig the service runs as ([server] rig_name)
    assert probe["this_rig"] is True and here_rig != OTHER_RIG
    here, there = TrialStore(engine, here_rig), TrialStore(engine, OTHER_RIG)
    made: list[tuple[TrialStore, int]] = []
    try:
        trials = {}
        for store, rig, target in ((here, here_rig, "RSA"), (there, OTHER_RIG, "LSA")):
            stopped = store.create_trial(target, "stiff-035", f"{rig} operator")
            made.append((store, stopped.id))
            store.start_trial(stopped.id)
            store.stop_trial(stopped.id)
            created = store.create_trial("RCCA", "soft-014", f"{rig} operator")
            made.append((store, created.id))
            trials[rig] = {"stopped": stopped.id, "created": created.id}
        yield {"here": here_rig, "there": OTHER_RIG, "trials": trials}
    finally:
        for store, trial_id in made:
            store.delete_trial(trial_id)
        engine.dispose()


def test_the_trial_list_shows_each_trials_rig_and_filters_by_rig(dashboard, service, two_rigs,
                                                                  artifacts):
    here, there = two_rigs["here"], two_rigs["there"]
    ours, theirs = (set(two_rigs["trials"][rig].values()) for rig in (here, there))
    listed = {t["id"]: t for t in service.api("viewer").get("/api/trials").json()}
    assert {(listed[i]["rig"], listed[i]["this_rig"]) for i in ours} == {(here, True)}
    assert {(listed[i]["rig"], listed[i]["this_rig"]) for i in theirs} == {(there, False)}

    session = dashboard("researcher")
    page = session.page
    rows = _wait_rows(page, lambda r: ours | theirs <= set(r), "both rigs' trials")
    assert {rows[i] for i in ours} == {here} and {rows[i] for i in theirs} == {there}
    for trial_id in ours:  # this service's rig is marked in its column
        assert _row(page, trial_id).get_by_test_id("trial-rig").get_attribute(
            "data-this-rig") == "true"
    for trial_id in theirs:
        assert _row(page, trial_id).get_by_test_id("trial-rig").get_attribute(
            "data-this-rig") is None

    select = page.get_by_test_id("trials-rig-filter")
    options = select.locator("option")
    values = [options.nth(i).get_attribute("value") for i in range(options.count())]
    labels = [options.nth(i).inner_text() for i in range(options.count())]
    every_rig = sorted({t["rig"] for t in listed.values()})
    assert values == ["", *every_rig] and labels[0] == "all rigs"
    assert labels[values.index(here)] == f"{here} (this rig)"
    assert labels[values.index(there)] == there
    assert select.locator(f'option[value="{here}"]').get_attribute("data-this-rig") == "true"
    assert _report(page, "")["LSA"]  # every rig's stopped trials: both rigs'

    # the other rig only: its trials, and its report
    select.select_option(there)
    rows = _wait_rows(page, lambda r: set(r.values()) == {there}, f"only {there}'s trials")
    assert set(rows) == theirs
    page.get_by_test_id("trial-list").locator("xpath=ancestor::section").screenshot(
        path=str(artifacts / "trial-list-rig-filter.png"))
    assert _report(page, there) == {"LSA": [two_rigs["trials"][there]["stopped"]]}

    # this rig only: none of the other rig's
    select.select_option(here)
    rows = _wait_rows(page, lambda r: set(r.values()) == {here}, f"only {here}'s trials")
    assert ours <= set(rows) and not theirs & set(rows)
    report = _report(page, here)
    assert two_rigs["trials"][here]["stopped"] in report["RSA"]
    assert not theirs & {i for ids in report.values() for i in ids}

    # all rigs again
    select.select_option("")
    _wait_rows(page, lambda r: ours | theirs <= set(r), "all rigs' trials again")
    _report(page, "")

    # the operator starts only this rig's trials: another rig's service records its own
    op = dashboard("operator").page
    _row(op, two_rigs["trials"][there]["created"]).wait_for(timeout=10_000)
    start_theirs = _row(op, two_rigs["trials"][there]["created"]).get_by_test_id("trial-start")
    start_ours = _row(op, two_rigs["trials"][here]["created"]).get_by_test_id("trial-start")
    assert start_theirs.is_disabled() and f"rig {there}" in start_theirs.get_attribute("title")
    assert start_ours.is_enabled()
    assert session.console.errors == []


def test_a_replay_longer_than_a_page_loads_page_by_page(dashboard, service, artifacts):
    op = service.api("operator")
    trial = op.post("/api/trials", json={"target": "LCCA", "guidewire": "stiff-035",
                                         "operator": "paging test"}).json()
    try:
        assert op.post(f"/api/trials/{trial['id']}/start").status_code == 200
        deadline = time.monotonic() + 60.0
        while op.get(f"/api/trials/{trial['id']}").json()["frames"] < 45:
            assert time.monotonic() < deadline, "fewer than 45 frames recorded in 60 s"
            time.sleep(0.1)  # polling with a deadline
        assert op.post(f"/api/trials/{trial['id']}/stop").status_code == 200
        frames = service.api("viewer").get(f"/api/trials/{trial['id']}/replay").json()["frames"]
        n, size = len(frames), 10
        assert n >= 45

        session = dashboard("viewer")
        page = session.page
        # the page's own replay module (one instance per URL): pages of `size` frames
        page.evaluate("async (size) => {"
                      " (await import('/js/replay.js')).paging.pageFrames = size; }", size)
        asked: list[dict[str, list[str]]] = []
        page.on("request", lambda r: asked.append(parse_qs(urlsplit(r.url).query))
                if f"/api/trials/{trial['id']}/replay?" in r.url else None)
        held: list[Any] = []  # the pages after the first, held back until released
        released = False

        def later_page(route: Any) -> None:
            if released:
                route.continue_()
            else:
                held.append(route)

        page.route(lambda url: "/replay?" in url and "offset=0&" not in url, later_page)
        button = _row(page, trial["id"]).get_by_test_id("replay-open")
        panel = open_replay(page, button)

        # the first page is shown and scrubbed while the second is still on its way
        page.wait_for_function("() => document.getElementById('replay-panel').dataset"
                               ".framesLoaded === '10'", timeout=10_000)
        deadline = time.monotonic() + 10.0
        while not held:
            assert time.monotonic() < deadline, f"no second page asked for: {asked}"
            page.wait_for_timeout(50)  # polling with a deadline
        progress = page.get_by_test_id("replay-progress")
        assert progress.is_visible()
        assert f"loading frames: {size} of {n}" in progress.inner_text()
        assert panel.get_attribute("data-loaded") == "false"
        assert panel.get_attribute("data-frame") == str(frames[0]["frame"])
        chart = page.get_by_test_id("replay-chart")
        page.wait_for_timeout(300)  # two animation frames: the chart of one page drawn
        partial_chart = chart.screenshot()
        panel.screenshot(path=str(artifacts / "replay-loading.png"))
        scrub = page.get_by_test_id("replay-scrub")
        scrub.focus()
        page.keyboard.press("End")  # past what is loaded: the newest loaded frame
        page.wait_for_function("(f) => document.getElementById('replay-panel').dataset"
                               ".frame === f", arg=str(frames[size - 1]["frame"]),
                               timeout=10_000)

        # the rest comes: every frame, in order, and the chart fills
        released = True
        for route in held:
            route.continue_()
        page.wait_for_function("() => document.getElementById('replay-panel').dataset"
                               ".loaded === 'true'", timeout=30_000)
        assert panel.get_attribute("data-frames-loaded") == str(n)
        assert panel.get_attribute("data-frames-total") == str(n)
        progress.wait_for(state="hidden", timeout=5_000)
        offsets = [int(q["offset"][0]) for q in asked]
        assert offsets == list(range(0, n, size)), offsets
        assert {q["limit"][0] for q in asked} == {str(size)}
        scrub.focus()
        page.keyboard.press("End")
        page.wait_for_function("(f) => document.getElementById('replay-panel').dataset"
                               ".frame === f", arg=str(frames[-1]["frame"]), timeout=10_000)
        assert f"frame {frames[-1]['frame']}" in page.get_by_test_id("replay-time").inner_text()
        page.wait_for_timeout(300)  # two animation frames: the whole chart drawn
        assert chart.screenshot() != partial_chart
        assert session.console.errors == []
    finally:
        op.delete(f"/api/trials/{trial['id']}")

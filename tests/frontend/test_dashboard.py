"""The dashboard in a real (headless) Chromium against `lumenforce serve` on the twin.

The tests share one service and its simulated robot, so they run in file order and each one
brings the robot where it needs it (tests/frontend/conftest.py).
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import shutil
import time
import tomllib
import zipfile
from pathlib import Path
from typing import Any

import pytest

from .conftest import (
    MEASURED,
    REPO,
    TOKENS,
    Service,
    Session,
    open_replay,
    summary,
    wait_signed_in,
)

pytestmark = pytest.mark.browser

JOG_CONTROLS = ("jog-insert", "jog-retract", "jog-rotate-cw", "jog-rotate-ccw")
CONTACT_HEADER = ["frame", "t_s", "contact_id", "s_mm", "x_mm", "y_mm", "fx_N", "fy_N", "f_N",
                  "fn_N", "ft_N", "f_lo_N", "f_hi_N"]
NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")

# A small copy of the live canvas (drawImage works for 2d and WebGL canvases), as bytes,
# plus how many distinct colours it has: enough to tell "drawn" and "changed".
CANVAS_SAMPLE_JS = """(canvas) => {
  const w = 200, h = 112;  // a fixed sample grid: a canvas resized by the layout still compares
  const c = document.createElement('canvas'); c.width = w; c.height = h;
  const g = c.getContext('2d'); g.drawImage(canvas, 0, 0, w, h);
  const d = g.getImageData(0, 0, w, h).data;
  const colours = new Set(); let hash = 0;
  for (let i = 0; i < d.length; i += 4) {
    const v = (d[i] << 16) | (d[i + 1] << 8) | d[i + 2];
    colours.add(v); hash = (Math.imul(hash, 31) + v + d[i + 3]) | 0;
  }
  return {width: canvas.width, height: canvas.height, colours: colours.size, hash,
          pixels: Array.from(d)};
}"""


def by_id(page: Any, name: str) -> Any:
    return page.get_by_test_id(name)


def number_in(text: str) -> float:
    match = NUMBER.search(text.replace("\u2212", "-"))
    assert match, f"no number in {text!r}"
    return float(match.group())


def insertion_text(page: Any) -> float:
    # a page just signed in shows "—" until its first robot message (late on a loaded
    # machine): the number once there is one
    page.wait_for_function("() => /\\d/.test(document.querySelector("
                           "'[data-testid=robot-insertion]').textContent)", timeout=10_000)
    return number_in(by_id(page, "robot-insertion").inner_text())


def wait_painted(page: Any, frames: int, timeout_ms: float = 20_000) -> None:
    """Until the page has painted `frames` more frames."""
    start = page.evaluate("window.lumenforce.framesPainted")
    page.wait_for_function(f"() => window.lumenforce.framesPainted >= {start + frames}",
                           timeout=timeout_ms)


def focus_body(page: Any) -> None:
    page.evaluate("() => { if (document.activeElement) document.activeElement.blur();"
                  " window.focus(); }")


def hold_and_watch(service: Service, page: Any, release: Any, hold_s: float = 1.5
                   ) -> dict[str, Any]:
    """While a control is held (pressed by the caller), sample the robot; then `release()`,
    which must make the page send a stop, and time how long until the robot's insertion
    velocity is back to ~0 (polling with a generous deadline: a loaded machine is slower).
    after_release: the page's robot requests from that stop on, in order."""
    requests: list[tuple[str, str]] = []

    def on_request(request: Any) -> None:
        if "/api/robot/" in request.url:
            requests.append((request.url.rsplit("/", 1)[-1], request.post_data or ""))

    page.on("request", on_request)
    start = service.robot()
    peak = 0.0
    end = time.monotonic() + hold_s
    while time.monotonic() < end:  # the hold itself: the user keeps the control pressed
        peak = max(peak, service.robot()["insertion_mm_s"])
        time.sleep(0.05)  # the hold itself: sampling while the user presses
    with page.expect_request(lambda r: r.url.endswith("/api/robot/stop"), timeout=10_000):
        release()
    released = time.monotonic()
    while True:
        state = service.robot()
        if abs(state["insertion_mm_s"]) < 0.05:
            stopped_s = time.monotonic() - released
            break
        if time.monotonic() - released > 20.0:
            pytest.fail(f"the robot still moves 20 s after the release: {state}")
        time.sleep(0.02)  # polling with a deadline
    rest = service.settle_robot()
    page.evaluate("0")  # deliver the page's pending request events
    page.remove_listener("request", on_request)
    kinds = [kind for kind, _ in requests]
    after = requests[len(kinds) - 1 - kinds[::-1].index("stop"):] if "stop" in kinds else []
    MEASURED.setdefault("release_to_rest_s", []).append(round(stopped_s, 3))
    return {"start_mm": start["insertion_mm"], "end_mm": rest["insertion_mm"],
            "peak_mm_s": peak, "stopped_s": stopped_s, "after_release": after}


def hold_until(service: Service, moved: Any, timeout_s: float = 20.0) -> None:
    """While the caller holds a control: poll the robot until moved(state) holds."""
    deadline = time.monotonic() + timeout_s
    while not moved(state := service.robot()):
        assert time.monotonic() < deadline, f"held {timeout_s} s and still {state}"
        time.sleep(0.02)  # polling with a deadline


def assert_release_ends_the_jog(watch: dict[str, Any]) -> None:
    """Released: the page sent a stop (hold_and_watch waited for it) and renewed no motion
    after it (the deadman would stop the robot even without that stop). How fast it comes to
    rest is for the benchmark, not a test on a shared machine: the time is kept in
    test-artifacts/frame_to_paint.json."""
    after = watch["after_release"]
    assert after and after[0][0] == "stop", watch
    moving = [body for kind, body in after if kind == "jog"
              and ('"insertion_mm_s":0' not in body.replace(" ", "")
                   or '"rotation_deg_s":0' not in body.replace(" ", ""))]
    assert moving == [], watch


def test_page_loads_signs_in_from_the_url_and_removes_the_token(dashboard, artifacts):
    session: Session = dashboard("operator")
    page = session.page
    assert "token=" not in page.url, page.url
    assert "token=" not in page.evaluate("location.href")
    assert "operator" in by_id(page, "role").inner_text().lower()
    for name in ("live-canvas", "wall-map", "cf-chart", "estop", *JOG_CONTROLS):
        assert by_id(page, name).is_visible(), name
    wait_painted(page, 30)
    wait_painted(page, 30)  # another second of frames: late errors (charts, images)
    page.screenshot(path=str(artifacts / "dashboard-operator.png"))
    assert session.console.errors == []


def test_the_sign_in_form_takes_a_token(dashboard, artifacts):
    session: Session = dashboard(None)
    page = session.page
    by_id(page, "signin-token").fill(TOKENS["viewer"])
    page.screenshot(path=str(artifacts / "signin.png"))
    by_id(page, "signin-submit").click()
    wait_signed_in(page, "viewer")
    assert "viewer" in by_id(page, "role").inner_text().lower()
    assert session.console.errors == []


def test_the_live_canvas_draws_and_changes(dashboard, service, artifacts):
    service.insertion_between(90.0, 200.0)  # a wire with contacts in the view
    page = dashboard("viewer").page
    canvas = by_id(page, "live-canvas")
    wait_painted(page, 10)
    first = canvas.evaluate(CANVAS_SAMPLE_JS)
    assert first["width"] > 0 and first["height"] > 0
    assert first["colours"] > 20, "the live canvas looks blank"
    service.jog_for(1.0, 15.0, 90.0)  # the wire moves: the drawing must follow
    wait_painted(page, 10)
    second = canvas.evaluate(CANVAS_SAMPLE_JS)
    changed = sum(a != b for a, b in zip(first["pixels"], second["pixels"], strict=True))
    assert second["hash"] != first["hash"] and changed > 50, changed
    canvas.screenshot(path=str(artifacts / "live-canvas.png"))


def test_holding_the_insert_button_moves_the_robot_and_release_stops_it(dashboard, service):
    service.insertion_between(20.0, 150.0)
    page = dashboard("operator").page
    before_text = insertion_text(page)
    box = by_id(page, "jog-insert").bounding_box()
    assert box is not None
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    watch = hold_and_watch(service, page, page.mouse.up)
    print(f"jog: {watch}")
    assert watch["end_mm"] > watch["start_mm"] + 2.0, watch
    assert watch["peak_mm_s"] > 1.0, watch
    assert_release_ends_the_jog(watch)
    page.wait_for_function(  # the telemetry on the page rises too
        f"() => parseFloat(document.querySelector('[data-testid=robot-insertion]')"
        f".textContent.replace('\u2212', '-')) > {before_text + 1.0}", timeout=5_000)
    assert insertion_text(page) == pytest.approx(watch["end_mm"], abs=1.0)


def test_holding_arrow_up_moves_the_robot_and_release_stops_it(dashboard, service):
    service.insertion_between(20.0, 150.0)
    page = dashboard("operator").page
    focus_body(page)
    before_text = insertion_text(page)
    page.keyboard.down("ArrowUp")
    watch = hold_and_watch(service, page, lambda: page.keyboard.up("ArrowUp"))
    print(f"jog: {watch}")
    assert watch["end_mm"] > watch["start_mm"] + 2.0, watch
    assert_release_ends_the_jog(watch)
    page.wait_for_function(
        f"() => parseFloat(document.querySelector('[data-testid=robot-insertion]')"
        f".textContent.replace('\u2212', '-')) > {before_text + 1.0}", timeout=5_000)


def test_a_held_jog_lapses_when_the_page_loses_focus(dashboard, service):
    """ArrowUp stays down, but another tab comes to the front: the jog must stop.

    Playwright emulates focus (every page believes it has it); turned off over CDP, the
    browser sends the page a real blur when the other tab is brought to the front."""
    service.insertion_between(20.0, 150.0)
    session: Session = dashboard("operator")
    page = session.page
    cdp = session.context.new_cdp_session(page)
    cdp.send("Emulation.setFocusEmulationEnabled", {"enabled": False})
    other = session.context.new_page()  # opening a tab takes the focus: open it first
    page.bring_to_front()
    focus_body(page)
    page.wait_for_function("() => document.hasFocus()", timeout=5_000)
    page.keyboard.down("ArrowUp")
    try:
        watch = hold_and_watch(service, page, other.bring_to_front, hold_s=1.0)
    finally:
        page.keyboard.up("ArrowUp")
    assert watch["peak_mm_s"] > 1.0, watch
    assert_release_ends_the_jog(watch)
    assert abs(service.settle_robot()["insertion_mm_s"]) < 0.05


def test_arrow_down_retracts_and_left_right_rotate(dashboard, service):
    service.insertion_between(40.0, 150.0)
    page = dashboard("operator").page
    focus_body(page)
    start = service.robot()
    page.keyboard.down("ArrowDown")
    hold_until(service, lambda r: r["insertion_mm"] < start["insertion_mm"] - 1.5)
    page.keyboard.up("ArrowDown")
    retracted = service.settle_robot()
    assert retracted["insertion_mm"] < start["insertion_mm"] - 1.0, (start, retracted)
    page.keyboard.down("ArrowRight")
    hold_until(service, lambda r: abs(r["rotation_deg"] - retracted["rotation_deg"]) > 10.0)
    page.keyboard.up("ArrowRight")
    cw = service.settle_robot()
    page.keyboard.down("ArrowLeft")
    hold_until(service, lambda r: abs(r["rotation_deg"] - cw["rotation_deg"]) > 10.0)
    page.keyboard.up("ArrowLeft")
    ccw = service.settle_robot()
    assert abs(cw["rotation_deg"] - retracted["rotation_deg"]) > 5.0, (retracted, cw)
    assert (cw["rotation_deg"] - retracted["rotation_deg"]) * (
        ccw["rotation_deg"] - cw["rotation_deg"]) < 0, (retracted, cw, ccw)


def test_a_viewer_cannot_jog(dashboard, service, artifacts):
    service.insertion_between(20.0, 150.0)
    session: Session = dashboard("viewer")
    page = session.page
    jog_requests: list[str] = []
    page.on("request", lambda r: jog_requests.append(r.url) if "/api/robot/jog" in r.url
            else None)
    for name in JOG_CONTROLS:
        assert by_id(page, name).is_disabled(), f"{name} is enabled for a viewer"
    assert by_id(page, "estop").is_visible()
    page.screenshot(path=str(artifacts / "dashboard-viewer.png"))
    start = service.robot()
    box = by_id(page, "jog-insert").bounding_box()
    assert box is not None
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    wait_painted(page, 30)  # held for a second of the page's frames
    page.mouse.up()
    focus_body(page)
    page.keyboard.down("ArrowUp")
    wait_painted(page, 30)
    page.keyboard.up("ArrowUp")
    end = service.robot()
    assert end["insertion_mm"] == pytest.approx(start["insertion_mm"], abs=0.01), (start, end)
    assert not end["jog_active"]
    assert jog_requests == [], "the viewer's page sent jog requests"


def test_the_operator_captures_the_roadmap_and_a_viewer_cannot(dashboard, service):
    viewer = dashboard("viewer").page
    assert by_id(viewer, "roadmap-capture").is_disabled()
    page = dashboard("operator").page
    button = by_id(page, "roadmap-capture")
    assert button.is_enabled()
    captures: list[int] = []
    page.on("response", lambda r: captures.append(r.status)
            if r.url.endswith("/api/config/roadmap") and r.request.method == "POST" else None)
    page.once("dialog", lambda dialog: dialog.dismiss())  # asked first: nothing happens
    button.click()
    page.once("dialog", lambda dialog: dialog.accept())
    button.click()
    toast = page.locator("#toast")
    toast.wait_for(state="visible", timeout=20_000)
    assert "Roadmap captured" in toast.inner_text(), toast.inner_text()
    assert "960×540 px" in toast.inner_text()  # the twin's camera in these tests
    assert captures == [200]  # one request: the dismissed dialog sent none


def test_the_operator_tares_the_ft_sensor_and_a_viewer_cannot(dashboard, service):
    viewer = dashboard("viewer").page
    assert by_id(viewer, "ft-tare").is_disabled()
    before = service.api("viewer").get("/api/ft/tare").json()
    page = dashboard("operator").page
    button = by_id(page, "ft-tare")
    assert button.is_enabled()
    # where the other tests left the wire touching the wall, the page asks before forcing it
    page.on("dialog", lambda dialog: dialog.accept())
    button.click()
    toast = page.locator("#toast")
    toast.wait_for(state="visible", timeout=20_000)
    assert "ared" in toast.inner_text(), toast.inner_text()  # "F/T tared" or "Tared, but"
    after = service.api("viewer").get("/api/ft/tare").json()
    assert after["tared_unix_s"] is not None
    assert before["tared_unix_s"] is None or after["tared_unix_s"] > before["tared_unix_s"]
    info = by_id(page, "ft-tare-info")
    deadline = time.monotonic() + 10.0
    while not info.inner_text().startswith("at "):
        assert time.monotonic() < deadline, info.inner_text()
        page.wait_for_timeout(50)  # polling with a deadline: the next "ft" message
    assert re.search(r"bias \d+\.\d+ N \(raw \d+\.\d+ N\)", info.inner_text()), info.inner_text()


def _trial_row(page: Any, trial_id: int) -> Any:
    return page.locator(f'[data-testid="trial-row"][data-trial-id="{trial_id}"]')


def test_a_trial_is_created_started_stopped_and_its_csv_downloaded(dashboard, service,
                                                                   artifacts, tmp_path):
    service.insertion_between(90.0, 200.0)  # contacts in every frame
    page = dashboard("operator").page
    before = {t["id"] for t in service.api("viewer").get("/api/trials").json()}
    by_id(page, "trial-target").select_option("RCCA")
    by_id(page, "trial-guidewire").fill("stiff-035")
    by_id(page, "trial-operator").fill("F2 browser test")
    by_id(page, "trial-create").click()
    deadline = time.monotonic() + 10.0
    new: list[dict[str, Any]] = []
    while not new and time.monotonic() < deadline:
        new = [t for t in service.api("viewer").get("/api/trials").json()
               if t["id"] not in before]
        time.sleep(0.1)  # polling with a deadline
    assert len(new) == 1, new
    trial = new[0]
    assert trial["target"] == "RCCA" and trial["operator"] == "F2 browser test"
    assert trial["status"] == "created"
    row = _trial_row(page, trial["id"])
    row.wait_for(timeout=10_000)
    row.get_by_test_id("trial-start").click()
    _wait_status(service, trial["id"], "recording")
    service.jog_for(2.0, 0.0, 90.0)  # turn the tip while recording: contacts change
    deadline = time.monotonic() + 60.0  # a loaded machine analyses fewer frames per second
    while service.api("viewer").get(f"/api/trials/{trial['id']}").json()["frames"] <= 10:
        assert time.monotonic() < deadline, "fewer than 11 frames recorded in 60 s"
        time.sleep(0.1)  # polling with a deadline
    page.screenshot(path=str(artifacts / "dashboard-recording.png"))
    row.get_by_test_id("trial-stop").click()
    stopped = _wait_status(service, trial["id"], "stopped")
    assert stopped["frames"] > 10, stopped
    by_id(page, "trial-list").screenshot(path=str(artifacts / "trial-list.png"))

    researcher = dashboard("researcher")
    rpage = researcher.page
    link = _trial_row(rpage, trial["id"]).get_by_test_id("trial-csv-contacts")
    link.wait_for(timeout=10_000)
    with rpage.expect_download(timeout=20_000) as info:
        link.click()
    download = info.value
    path = tmp_path / "contacts.csv"
    download.save_as(path)
    assert download.failure() is None
    rows = list(csv.reader(io.StringIO(path.read_text())))
    assert rows[0] == CONTACT_HEADER
    assert len(rows) > 10, "no contacts recorded"
    assert {int(r[0]) for r in rows[1:]} and all(len(r) == len(CONTACT_HEADER)
                                                  for r in rows[1:])
    assert researcher.console.errors == []


def test_a_trial_is_archived_by_the_researcher_and_deleted_by_the_operator(dashboard, service,
                                                                            tmp_path):
    op = service.api("operator")
    trial = op.post("/api/trials", json={"target": "LSA", "guidewire": "stiff-035",
                                         "operator": "delete test"}).json()
    assert op.post(f"/api/trials/{trial['id']}/start").status_code == 200
    viewer = dashboard("viewer").page
    _trial_row(viewer, trial["id"]).wait_for(timeout=10_000)
    assert _trial_row(viewer, trial["id"]).get_by_test_id("trial-delete").is_disabled()
    page = dashboard("operator").page
    row = _trial_row(page, trial["id"])
    row.wait_for(timeout=10_000)
    assert row.get_by_test_id("trial-delete").is_disabled()  # recording: stop it first
    assert op.post(f"/api/trials/{trial['id']}/stop").status_code == 200
    rpage = dashboard("researcher").page
    link = _trial_row(rpage, trial["id"]).get_by_test_id("trial-archive")
    link.wait_for(timeout=10_000)
    with rpage.expect_download(timeout=20_000) as info:
        link.click()
    path = tmp_path / "trial.zip"
    info.value.save_as(path)
    names = set(zipfile.ZipFile(path).namelist())
    assert f"trial-{trial['id']}/config.json" in names
    assert f"trial-{trial['id']}/resultant.csv" in names
    button = row.get_by_test_id("trial-delete")
    deadline = time.monotonic() + 10.0
    while button.is_disabled():  # the list refreshes: now stopped
        assert time.monotonic() < deadline, "the delete button stays disabled"
        page.wait_for_timeout(100)  # polling with a deadline
    deletes: list[int] = []
    page.on("response", lambda r: deletes.append(r.status)
            if r.request.method == "DELETE" and f"/api/trials/{trial['id']}" in r.url else None)
    page.once("dialog", lambda dialog: dialog.dismiss())  # asked first: nothing happens
    button.click()
    page.once("dialog", lambda dialog: dialog.accept())
    button.click()
    row.wait_for(state="detached", timeout=10_000)
    assert deletes == [204]
    assert op.get(f"/api/trials/{trial['id']}").status_code == 404


def test_a_stopped_trial_replays_its_overlay_images_and_chart(dashboard, service, artifacts):
    service.insertion_between(90.0, 200.0)  # contacts in every frame
    op = service.api("operator")
    trial = op.post("/api/trials", json={"target": "RCCA", "guidewire": "stiff-035",
                                         "operator": "replay test"}).json()
    assert op.post(f"/api/trials/{trial['id']}/start").status_code == 200
    service.jog_for(2.5, 0.0, 90.0)  # the tip turns: the overlay changes along the trial
    assert op.post(f"/api/trials/{trial['id']}/stop").status_code == 200
    replay = service.api("viewer").get(f"/api/trials/{trial['id']}/replay").json()
    assert len(replay["frames"]) >= 5 and replay["images"], (len(replay["frames"]),
                                                             replay["images"])
    page = dashboard("viewer").page  # any role replays
    button = _trial_row(page, trial["id"]).get_by_test_id("replay-open")
    panel = open_replay(page, button)
    assert panel.get_attribute("data-trial-id") == str(trial["id"])
    first = replay["frames"][0]["frame"]
    assert panel.get_attribute("data-frame") == str(first)
    canvas = by_id(page, "replay-canvas")
    page.wait_for_timeout(300)  # two animation frames: the first frame drawn (then compared)
    before = canvas.screenshot()
    scrub = by_id(page, "replay-scrub")
    scrub.press("End")  # the slider to the last frame (focused and pressed in one action)
    last = replay["frames"][-1]["frame"]
    deadline = time.monotonic() + 30.0  # a loaded CI machine's browser took over 10 s once
    resend = time.monotonic() + 3.0
    while panel.get_attribute("data-frame") != str(last):
        assert time.monotonic() < deadline, panel.get_attribute("data-frame")
        if time.monotonic() > resend:  # a key lost under load (the slider stayed put): again
            scrub.press("End")
            resend = time.monotonic() + 3.0
        page.wait_for_timeout(50)  # polling with a deadline
    assert f"frame {last}" in by_id(page, "replay-time").inner_text()
    page.wait_for_timeout(300)  # the scrubbed frame drawn
    assert canvas.screenshot() != before  # another overlay (and image) is shown
    page.screenshot(path=str(artifacts / "dashboard-replay.png"))
    # play from the start at 4x: the frames advance on their own
    scrub.focus()
    page.keyboard.press("Home")
    by_id(page, "replay-speed").select_option("4")
    by_id(page, "replay-play").click()
    deadline = time.monotonic() + 15.0
    while panel.get_attribute("data-frame") == str(first):
        assert time.monotonic() < deadline, "playing does not advance"
        page.wait_for_timeout(50)  # polling with a deadline


def _wait_text(locator: Any, part: str, timeout_s: float = 15.0) -> str:
    deadline = time.monotonic() + timeout_s
    while part not in (text := locator.inner_text()):
        assert time.monotonic() < deadline, f"{part!r} not in {text!r}"
        time.sleep(0.05)  # polling with a deadline
    return text


def test_the_operator_sets_up_the_rig_in_the_setup_panel_and_a_viewer_reads_it(
        dashboard, service, tmp_path):
    viewer = dashboard("viewer").page
    by_id(viewer, "setup-panel").wait_for(timeout=10_000)
    assert by_id(viewer, "setup-cf-limit").is_disabled()
    assert by_id(viewer, "setup-persist").is_disabled()
    api = service.api("operator")
    safety0 = api.get("/api/config/safety").json()
    guidewire0 = api.get("/api/config/guidewire").json()
    distance0 = api.get("/api/config/segmentation").json()["contact_distance_px"]
    page = dashboard("operator").page
    page.locator('[data-testid="setup-panel"][data-loaded="true"]').wait_for(timeout=15_000)
    try:
        # safety: the new limit is in force and said so
        by_id(page, "setup-cf-limit").fill("0.27")
        by_id(page, "setup-safety-apply").click()
        _wait_text(by_id(page, "setup-safety-effect"), "CF limit 0.27 N")
        assert api.get("/api/config/safety").json()["cf_limit_N"] == 0.27
        # a bad value is refused naming the key, and nothing changes
        by_id(page, "setup-cf-limit").fill("500")
        by_id(page, "setup-safety-apply").click()
        _wait_text(by_id(page, "setup-safety-effect"), "cf_limit_N")
        assert api.get("/api/config/safety").json()["cf_limit_N"] == 0.27
        # guidewire: a library profile, then an uploaded EI CSV
        by_id(page, "setup-guidewire-select").select_option("super-stiff-035")
        by_id(page, "setup-guidewire-apply").click()
        _wait_text(by_id(page, "setup-guidewire-effect"), "super-stiff-035")
        assert api.get("/api/config/guidewire").json()["profile"] == "super-stiff-035"
        csv_file = tmp_path / "my-wire.csv"
        csv_file.write_text("distance_from_tip_mm,ei_Nmm2\n0,4\n50,120\n150,350\n500,350\n")
        by_id(page, "setup-guidewire-file").set_input_files(str(csv_file))
        _wait_text(by_id(page, "setup-guidewire-effect"), "uploaded my-wire.csv")
        assert api.get("/api/config/guidewire").json()["csv"] is True
        # segmentation: one parameter
        distance = distance0 + 0.5
        key_input = page.locator('[data-testid="setup-seg-contact_distance_px"]')
        key_input.fill(str(distance))
        by_id(page, "setup-segmentation-apply").click()
        _wait_text(by_id(page, "setup-segmentation-effect"), "applied: contact_distance_px")
        assert api.get("/api/config/segmentation").json()["contact_distance_px"] == distance
        # written back to RIG.toml for the next start
        by_id(page, "setup-persist").click()
        note = _wait_text(by_id(page, "setup-panel").locator(".panel-head .hint"), "written to")
        path = note.split("written to ", 1)[1].rsplit(":", 1)[0]
        saved = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        assert saved["safety"]["cf_limit_N"] == 0.27
        assert saved["segmentation"]["contact_distance_px"] == distance
        assert Path(saved["guidewire"]["profile"]).name.startswith("my-wire")  # kept in data_dir
    finally:
        api.put("/api/config/safety", json=safety0)
        api.put("/api/config/guidewire", json={"profile": guidewire0["profile"],
                                               "diameter_mm": guidewire0["diameter_mm"]})
        api.put("/api/config/segmentation", json={"contact_distance_px": distance0})


def _wait_status(service: Service, trial_id: int, status: str) -> dict[str, Any]:
    deadline = time.monotonic() + 10.0
    while True:
        info = service.api("viewer").get(f"/api/trials/{trial_id}").json()
        if info["status"] == status:
            return info
        if time.monotonic() > deadline:
            pytest.fail(f"trial {trial_id} is {info['status']!r}, expected {status!r}")
        time.sleep(0.1)  # polling with a deadline


def test_frame_to_paint_delay(dashboard, service, frame_to_paint):
    service.insertion_between(90.0, 200.0)
    page = dashboard("viewer").page
    wait_painted(page, 10)
    painted0, frame0, t0 = page.evaluate(
        "[window.lumenforce.framesPainted, window.lumenforce.lastFrame.frame,"
        " performance.now()]")
    wait_painted(page, 150, timeout_ms=30_000)
    hook = page.evaluate("""() => {const l = window.lumenforce;
      return {painted: l.framesPainted, frame: l.lastFrame.frame, t: performance.now(),
              paint: Array.from(l.frameToPaintMs), server: Array.from(l.serverLatencyMs || [])}}""")
    elapsed_s = (hook["t"] - t0) / 1000.0
    paint = [float(x) for x in hook["paint"] if x is not None][-150:]
    assert len(paint) >= 100, len(paint)
    frame_to_paint.update({
        "frame_to_paint": summary(paint),
        "server_latency": summary([float(x) for x in hook["server"][-150:]])
        if hook["server"] else None,
        "painted_fps": round((hook["painted"] - painted0) / elapsed_s, 2),
        "frame_messages_fps": round((hook["frame"] - frame0) / elapsed_s, 2),
        "camera_fps": service.api("viewer").get("/api/health").json()["loop"]["camera_fps"],
    })
    print(f"frame-to-paint: {frame_to_paint}")
    # the numbers are measurements (kept in test-artifacts/), not a timed test on a shared
    # machine; what must hold anywhere: the page paints the newest frame, it never queues
    # frames up (a queue grows to seconds over 150 frames on a slow machine)
    assert frame_to_paint["frame_to_paint"]["median_ms"] < 1000.0, frame_to_paint
    assert hook["painted"] - painted0 >= 100


def test_an_over_limit_force_shows_the_alarm(dashboard, service, artifacts):
    service.insertion_between(90.0, 200.0)
    page = dashboard("operator").page
    alarm = by_id(page, "alarm")
    assert alarm.count() == 0 or not alarm.is_visible(), "an alarm before any limit"
    try:
        service.set_safety(0.001, stop_on_limit=False)  # the lowest limit allowed: 1 mN
        service.jog_for(1.0, 10.0)  # push the wire in: its contacts exceed the tiny limit
        page.wait_for_function(
            "() => window.lumenforce.lastFrame && window.lumenforce.lastFrame.contacts.length"
            " > 0", timeout=10_000)
        alarm.wait_for(state="visible", timeout=10_000)
        text = alarm.inner_text()
        assert re.search(r"limit|CF|force", text, re.IGNORECASE), text
        page.screenshot(path=str(artifacts / "alarm.png"))
        # it names the limit in force, not the one the page knew before the change
        page.wait_for_function(
            "() => document.querySelector('[data-testid=alarm]').textContent"
            ".includes('0.0010')", timeout=5_000)
    finally:
        service.set_safety(5.0, stop_on_limit=True)
    alarm.wait_for(state="hidden", timeout=10_000)  # the force fell below the limit again


def test_the_connection_banner_shows_when_the_websocket_is_cut(dashboard, service,
                                                               artifacts):
    """The websocket is routed through Playwright: closing the route cuts the page's
    connection (the service stays up) and refusing the reconnects keeps it down."""
    state: dict[str, Any] = {"cut": False, "routes": []}

    def route(ws: Any) -> None:
        if state["cut"]:
            ws.close(code=1011, reason="cut by the test")
            return
        ws.connect_to_server()
        state["routes"].append(ws)

    session: Session = dashboard("viewer", before_goto=lambda p: p.route_web_socket(
        re.compile(r"/ws/live"), route))
    page = session.page
    banner = by_id(page, "connection-banner")
    # live first (on a loaded machine the first frames may arrive late: NOT LIVE for a moment)
    wait_painted(page, 10)
    banner.wait_for(state="hidden", timeout=20_000)
    state["cut"] = True
    for ws in state["routes"]:
        ws.close(code=1011, reason="cut by the test")
    page.wait_for_function("() => window.lumenforce.connected === false", timeout=10_000)
    banner.wait_for(state="visible", timeout=10_000)
    assert banner.inner_text().strip(), "the banner says nothing"
    page.screenshot(path=str(artifacts / "connection-lost.png"))
    state["cut"] = False  # let the next reconnect through
    page.wait_for_function("() => window.lumenforce.connected === true", timeout=20_000)
    banner.wait_for(state="hidden", timeout=10_000)


def test_frames_that_stop_coming_are_shown_as_not_live(dashboard, service, artifacts):
    """Frames held back on the way (the link stays up: robot and health still arrive) age on
    the page: the frame age counts up, the force panels grey and the banner says NOT LIVE;
    when frames flow again the page is live again."""
    state: dict[str, Any] = {"hold": False}

    def route(ws: Any) -> None:
        server = ws.connect_to_server()

        def from_server(message: Any) -> None:
            if (state["hold"] and isinstance(message, str)
                    and json.loads(message).get("type") == "frame"):
                return
            ws.send(message)

        server.on_message(from_server)

    service.insertion_between(90.0, 200.0)
    session: Session = dashboard("viewer", before_goto=lambda p: p.route_web_socket(
        re.compile(r"/ws/live"), route))
    page = session.page
    wait_painted(page, 10)
    age = by_id(page, "frame-age")
    assert re.fullmatch(r"\d+ ms", age.inner_text().strip()), age.inner_text()
    assert number_in(age.inner_text()) < 1000, age.inner_text()
    assert not page.evaluate("document.body.classList.contains('stale')")
    state["hold"] = True
    page.wait_for_function("() => document.body.classList.contains('stale')", timeout=10_000)
    banner = by_id(page, "connection-banner")
    banner.wait_for(state="visible", timeout=10_000)
    # the banner is redrawn on its own tick: it may first show another line (a loaded machine
    # raises the monitoring alarm too), so wait for the NOT LIVE line itself
    page.wait_for_function("() => document.getElementById('connection-banner')"
                           ".innerText.includes('NOT LIVE')", timeout=10_000)
    assert "NOT LIVE" in banner.inner_text(), banner.inner_text()
    assert number_in(age.inner_text()) > 1000, age.inner_text()
    assert page.evaluate("window.lumenforce.connected") is True  # stale, not disconnected
    page.screenshot(path=str(artifacts / "not-live.png"))
    state["hold"] = False
    page.wait_for_function("() => !document.body.classList.contains('stale')", timeout=10_000)
    banner.wait_for(state="hidden", timeout=10_000)
    assert session.console.errors == []


def test_the_analysed_rate_is_shown_and_falling_behind_says_what_limits_it(dashboard, service):
    """The health messages' loop rate shows beside the live view; when the service reports the
    analysis behind the camera (here: the health message rewritten on its way, as a slow
    machine would send it), the page says so, in the warning colour, and what limits it."""
    state: dict[str, Any] = {"behind": False}

    def route(ws: Any) -> None:
        server = ws.connect_to_server()

        def from_server(message: Any) -> None:
            if state["behind"] and isinstance(message, str):
                data = json.loads(message)
                if data.get("type") == "health":
                    data["loop"].update(loop_fps=8.6, camera_fps=30.0, keeping_up=False,
                                        limited_by="analysis", analyze_p50_ms=104.0)
                    message = json.dumps(data)
            ws.send(message)

        server.on_message(from_server)

    session: Session = dashboard("viewer", before_goto=lambda p: p.route_web_socket(
        re.compile(r"/ws/live"), route))
    page = session.page
    shown = by_id(page, "throughput")
    shown.wait_for(state="visible", timeout=20_000)
    # the true rate first (this shared machine may itself fall behind the twin's 30 FPS)
    assert re.search(r"analysing \d+\.\d of \d+ FPS", shown.inner_text()), shown.inner_text()
    state["behind"] = True
    page.wait_for_function("() => document.getElementById('throughput')"
                           ".innerText.includes('8.6 of 30')", timeout=10_000)
    assert page.evaluate("document.getElementById('throughput').classList.contains('behind')")
    text = shown.inner_text()
    assert "Behind the camera: analysing 8.6 of 30 FPS" in text, text
    assert "limited by the analysis (104 ms a frame)" in text, text
    assert session.console.errors == []


def test_dashboard_screenshot_for_the_readme(dashboard, service, artifacts):
    """A dashboard mid-trial (contacts, charts, the wall map filling), into test-artifacts/;
    with LUMENFORCE_UPDATE_SCREENSHOT=1 also the README's docs/dashboard.png (the test run
    never writes a tracked file otherwise)."""
    service.insertion_between(130.0, 200.0)
    op = service.api("operator")
    trial = op.post("/api/trials", json={"target": "LCCA", "guidewire": "stiff-035",
                                         "operator": "F2", "notes": "README screenshot"})
    trial.raise_for_status()
    page = dashboard("operator").page
    assert op.post(f"/api/trials/{trial.json()['id']}/start").status_code == 200
    try:
        service.jog_for(2.5, 8.0, 60.0)
        wait_painted(page, 20)
        wait_painted(page, 15)  # the charts and the map have drawn those too
        page.screenshot(path=str(artifacts / "dashboard-trial.png"))
        shot = artifacts / "dashboard-trial-full.png"  # every panel: the README's picture
        page.screenshot(path=str(shot), full_page=True)
        for name in ("cf-chart", "resultant-chart", "stress-chart", "wall-map"):
            by_id(page, name).screenshot(path=str(artifacts / f"{name}.png"))
        # the report is the researcher's (the operator's page does not show it)
        by_id(dashboard("researcher").page, "report-by-target").screenshot(
            path=str(artifacts / "report-by-target.png"))
    finally:
        op.post(f"/api/trials/{trial.json()['id']}/stop")
    assert shot.stat().st_size > 20_000
    if os.environ.get("LUMENFORCE_UPDATE_SCREENSHOT") == "1":
        shutil.copyfile(shot, REPO / "docs" / "dashboard.png")

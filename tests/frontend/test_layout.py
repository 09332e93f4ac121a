"""The dashboard at a glance, on a laptop: what the operator must see without scrolling, and
readouts that do not mislead (no contact is not 0 N, inactive chips are hidden, stress keeps
its digits, one colour scale for contact force, no report panel for roles that cannot use it).

Same fixtures as test_dashboard.py: one `lumenforce serve` on the twin shared by the package,
Debian's Chromium (tests/frontend/conftest.py). Each test brings the robot where it needs it.
The tests share one signed-in page per role for the module (a sign-in is a new browser
context, a page load and a websocket); the laptop windows are one page resized in turn.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import pytest

from .conftest import VIEWPORT, Service, Session, open_dashboard

pytestmark = pytest.mark.browser

LAPTOPS = [(1280, 720), (1366, 768), (1600, 1000)]

# The bounding boxes (viewport coordinates, CSS px) of what must be seen at a glance.
BOXES_JS = """() => {
  const box = (el) => { const r = el.getBoundingClientRect();
    return {left: r.left, top: r.top, right: r.right, bottom: r.bottom,
            width: r.width, height: r.height}; };
  const q = (sel) => document.querySelector(sel);
  const out = {
    'live view': box(q('[data-testid=live-canvas]')),
    'maximal CF readout': box(q('#max-cf')),
    'maximal CF panel': box(q('#readout')),
    'jog pad': box(q('#jog-panel .pad')),
    'e-stop': box(q('[data-testid=estop]')),
  };
  for (const id of ['jog-insert', 'jog-retract', 'jog-rotate-cw', 'jog-rotate-ccw'])
    out[id] = box(q(`[data-testid=${id}]`));
  return {boxes: out, scrollX: window.scrollX, scrollY: window.scrollY,
          width: document.documentElement.clientWidth,
          height: document.documentElement.clientHeight};
}"""


@pytest.fixture(scope="module")
def pages(browser, service: Service) -> Iterator[Any]:
    """One signed-in dashboard per role for the module (opened when first asked for)."""
    sessions: dict[str, Session] = {}

    def get(role: str) -> Session:
        if role not in sessions:
            sessions[role] = open_dashboard(browser, service, role)
        return sessions[role]

    yield get
    for session in sessions.values():
        with contextlib.suppress(Exception):
            session.context.close()


def painted(page: Any, frames: int = 5, timeout_ms: float = 20_000) -> None:
    start = page.evaluate("window.lumenforce.framesPainted")
    page.wait_for_function(f"() => window.lumenforce.framesPainted >= {start + frames}",
                           timeout=timeout_ms)


def module(page: Any, path: str, body: str) -> Any:
    """Evaluate `body` (an expression of `m`, the module at `path` of the page's origin)."""
    return page.evaluate(f"async () => {{ const m = await import({path!r}); return {body}; }}")


@pytest.mark.parametrize(("width", "height"), LAPTOPS, ids=[f"{w}x{h}" for w, h in LAPTOPS])
def test_live_view_max_cf_jog_pad_and_estop_fit_the_window(pages, artifacts, width, height):
    session: Session = pages("operator")  # one page, resized to each laptop's window
    page = session.page
    page.set_viewport_size({"width": width, "height": height})
    try:
        painted(page)
        page.evaluate("() => new Promise((ok) => requestAnimationFrame("
                      "() => requestAnimationFrame(ok)))")
        got = page.evaluate(BOXES_JS)
        page.screenshot(path=str(artifacts / f"layout-{width}x{height}.png"))
    finally:
        page.set_viewport_size(VIEWPORT)
    assert got["scrollX"] == 0 and got["scrollY"] == 0, got
    assert got["width"] <= width and got["height"] <= height, got
    outside = {name: b for name, b in got["boxes"].items()
               if not (b["width"] > 0 and b["height"] > 0 and b["left"] >= 0 and b["top"] >= 0
                       and b["right"] <= got["width"] and b["bottom"] <= got["height"])}
    assert outside == {}, f"not inside the {width}x{height} window: {outside}"
    # the live view is the largest thing on the screen, not a strip
    live = got["boxes"]["live view"]
    assert live["width"] >= 0.4 * width and live["height"] >= 0.5 * height, live
    assert session.console.errors == []


def test_no_contact_reads_no_contact_not_zero_newtons(pages, service: Service):
    service.insertion_between(15.0, 35.0)  # the wire is in the view but free of the wall
    page = pages("viewer").page
    page.wait_for_function(
        "() => { const f = window.lumenforce.lastFrame;"
        " return f && f.status === 'ok' && f.contacts.length === 0; }", timeout=20_000)
    page.wait_for_function(
        "() => document.getElementById('max-cf-value').textContent === 'no contact'",
        timeout=10_000)
    readout = page.locator("#max-cf")
    assert "no contact" in readout.inner_text()
    assert not page.locator("#max-cf .unit").is_visible(), "a unit after 'no contact'"
    assert "0.0000" not in readout.inner_text()


def test_the_max_cf_text_of_a_frame(pages):
    page = pages("viewer").page
    got = module(page, "/js/format.js", """[
      m.maxCfText(null),
      m.maxCfText({status: 'ok', contacts: [], max_f_N: null}),
      m.maxCfText({status: 'ok', contacts: [], max_f_N: 0}),
      m.maxCfText({status: 'ok', contacts: [{id: 1, f_N: 0.0123}], max_f_N: 0.0123}),
      m.maxCfText({status: 'ok', contacts: [{id: 1, f_N: 0}], max_f_N: 0}),
      m.maxCfText({status: 'no_wire', contacts: [], max_f_N: null}),
    ]""")
    assert got == ["—", "no contact", "no contact", "0.012", "0.0000", "—"], got


def test_stress_keeps_significant_digits(pages):
    page = pages("viewer").page
    got = module(page, "/js/format.js",
                 "[0.2, 0.234, 4.56, 9.94, 12.3, 480.6, 0, null, 0.0012].map(m.megapascals)")
    assert got == ["0.20", "0.23", "4.6", "9.9", "12", "481", "0", "—", "0.0012"], got
    shown = page.locator("#max-stress").inner_text()
    assert shown == "—" or shown.endswith(" MPa"), shown


def test_inactive_robot_chips_are_hidden_and_the_estop_chip_shows_when_latched(
        pages, service: Service):
    service.settle_robot()
    assert not service.robot()["estop"]
    page = pages("operator").page
    page.wait_for_function("() => document.getElementById('robot-state').textContent !== '—'",
                           timeout=20_000)
    for chip in ("flag-estop", "flag-blocked", "flag-jog"):
        assert not page.locator(f"#{chip}").is_visible(), f"{chip} drawn while inactive"
    try:
        page.get_by_test_id("estop").click()
        page.locator("#flag-estop").wait_for(state="visible", timeout=10_000)
        assert "e-stop" in page.locator("#flag-estop").inner_text()
    finally:
        service.api("operator").post("/api/robot/reset").raise_for_status()
    page.locator("#flag-estop").wait_for(state="hidden", timeout=10_000)
    assert not service.robot()["estop"]


def test_one_colour_scale_for_contact_force(pages):
    """The live view's arrows and the wall map colour a force the same way (0 .. CF limit),
    and the arrows' length scale is the documented one."""
    page = pages("viewer").page
    colours = module(page, "/js/colors.js", """({
      zero: m.forceColor(0, 5), limit: m.forceColor(5, 5), over: m.forceColor(6, 5),
      small: m.forceColor(0.005, 5), sameFraction: m.forceColor(0.15, 0.3) === m.forceColor(2.5, 5),
      blue: m.scaleColor(0), red: m.scaleColor(1), magenta: m.OVER_LIMIT,
      noLimit: m.forceColor(0.005, null, 0.01) === m.scaleColor(0.5) })""")
    assert colours["zero"] == colours["blue"] and colours["small"] == colours["blue"], colours
    assert colours["limit"] == colours["red"] and colours["over"] == colours["magenta"], colours
    assert colours["sameFraction"] and colours["noLimit"], colours
    lengths = module(page, "/js/liveview.js",
                     "[0, 1.25, 5, 20].map((f) => m.arrowLengthPx(f, 5))")
    assert lengths[0] == 14 and lengths[1] == 52 and lengths[2] == 90, lengths
    assert lengths[3] == pytest.approx(14 + 76 * 2 ** 0.5), lengths


def test_the_report_panel_is_only_for_the_researcher(pages):
    for role in ("viewer", "operator"):
        page = pages(role).page
        assert not page.locator("#report-panel").is_visible(), role
    page = pages("researcher").page
    page.locator("#report-panel").wait_for(state="visible", timeout=10_000)
    # the table fills when /api/reports/by-target answers
    page.get_by_test_id("report-by-target").wait_for(state="visible", timeout=10_000)

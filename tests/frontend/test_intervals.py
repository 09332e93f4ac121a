"""How sure each force is, on the dashboard: the 90 % interval (f_lo_N .. f_hi_N of each
contact, max_f_lo_N .. max_f_hi_N of the frame) beside the maximal-CF readout, as a band
around each contact's line in the CF chart, as a whisker along each force arrow, and the same
in the replay; frames without intervals (null, or recorded before: no keys) draw without them.

Same fixtures as test_dashboard.py: one `lumenforce serve` on the twin shared by the package,
Debian's Chromium (tests/frontend/conftest.py). Each test brings the robot where it needs it.
"""

from __future__ import annotations

import time
from typing import Any

import pytest

from .conftest import Service, Session, open_replay

pytestmark = pytest.mark.browser

CONTACT_WITH_INTERVAL_JS = """() => { const f = window.lumenforce.lastFrame;
  return Boolean(f && f.status === 'ok' && f.contacts.length > 0
                 && Number.isFinite(f.max_f_lo_N) && Number.isFinite(f.max_f_hi_N)); }"""

# The readout and the frame it shows, read in an animation frame after the page's own render
# loop has drawn (the readout is then the newest frame's).
READOUT_AND_FRAME_JS = """() => new Promise((ok) => requestAnimationFrame(() => {
  const f = window.lumenforce.lastFrame;
  ok({value: document.getElementById('max-cf-value').textContent,
      interval: document.querySelector('[data-testid=max-cf-interval]').textContent,
      frame: f && {frame: f.frame, max_f_N: f.max_f_N, lo: f.max_f_lo_N, hi: f.max_f_hi_N,
                   contacts: f.contacts.length}});
}))"""


def newtons(value: float) -> str:
    """format.js newtons(): the digits the dashboard shows for a force in N."""
    a = abs(value)
    digits = 1 if a >= 10 else 2 if a >= 1 else 3 if a >= 0.01 else 4
    return f"{value:.{digits}f}"


def module(page: Any, path: str, body: str) -> Any:
    """Evaluate `body` (an expression of `m`, the module at `path` of the page's origin)."""
    return page.evaluate(f"async () => {{ const m = await import({path!r}); return {body}; }}")


def with_contacts(service: Service, page: Any) -> None:
    """The wire pressed on the wall, and a frame with contacts and a known interval shown."""
    service.insertion_between(90.0, 200.0)  # a wire with contacts in the view
    page.wait_for_function(CONTACT_WITH_INTERVAL_JS, timeout=20_000)


def test_the_readout_shows_the_interval_of_the_maximal_cf(dashboard, service: Service):
    page = dashboard("viewer").page
    with_contacts(service, page)
    deadline = time.monotonic() + 10.0
    while True:  # the robot rests, but the estimate moves a little from frame to frame
        got = page.evaluate(READOUT_AND_FRAME_JS)
        f = got["frame"]
        if f and f["contacts"] and f["lo"] is not None and f["hi"] is not None:
            expected = f"(90 %: {newtons(f['lo'])}–{newtons(f['hi'])} N)"
            if got["interval"] == expected and got["value"] == newtons(f["max_f_N"]):
                break
        assert time.monotonic() < deadline, got
        page.wait_for_timeout(50)  # polling with a deadline
    assert f["lo"] <= f["hi"], f
    assert page.get_by_test_id("max-cf-interval").is_visible()


def test_the_interval_text_of_a_frame(dashboard):
    page = dashboard("viewer").page
    got = module(page, "/js/format.js", """[
      m.maxCfIntervalText(null),
      m.maxCfIntervalText({status: 'ok', contacts: [], max_f_N: 0, max_f_lo_N: null,
                           max_f_hi_N: null}),
      m.maxCfIntervalText({status: 'ok', contacts: [{id: 1, f_N: 0.123}], max_f_N: 0.123,
                           max_f_lo_N: 0.1, max_f_hi_N: 0.15}),
      m.maxCfIntervalText({status: 'ok', contacts: [{id: 1, f_N: 0.123}], max_f_N: 0.123,
                           max_f_lo_N: null, max_f_hi_N: null}),
      m.maxCfIntervalText({status: 'ok', contacts: [{id: 1, f_N: 0.123}], max_f_N: 0.123}),
      m.maxCfIntervalText({status: 'no_wire', contacts: [], max_f_N: null}),
    ]""")
    assert got == ["", "", "(90 %: 0.100–0.150 N)", "interval unknown", "interval unknown", ""], got


DIFF_JS = """async () => {
      const charts = window.lumenforce.charts;
      const canvas = document.querySelector('[data-testid=cf-chart] canvas');
      const grab = () => canvas.getContext('2d')
        .getImageData(0, 0, canvas.width, canvas.height).data;
      const tick = async () => { await Promise.resolve(); await Promise.resolve(); };
      const withBands = grab();
      charts.setBandsShown(false); await tick();
      const without = grab(); const bandsHidden = charts.cfBandsDrawn;
      charts.setBandsShown(true); await tick();
      let changed = 0;
      for (let i = 0; i < withBands.length; i += 4) {
        if (withBands[i] !== without[i] || withBands[i + 1] !== without[i + 1]
            || withBands[i + 2] !== without[i + 2]
            || withBands[i + 3] !== without[i + 3]) changed++;
      }
      return {changed, bandsHidden, bandsShown: charts.cfBandsDrawn};
    }"""


def test_the_cf_chart_draws_a_band_of_the_interval_around_each_contact(
        dashboard, service: Service, artifacts):
    session: Session = dashboard("viewer")
    page = session.page
    with_contacts(service, page)
    chart = page.get_by_test_id("cf-chart")
    page.wait_for_function(
        "() => Number(document.querySelector('[data-testid=cf-chart]').dataset.bands) > 0",
        timeout=10_000)
    assert "band: 90 % interval" in page.locator("#cf-chart-note").inner_text()
    # the same data and scales drawn with and without the bands, within one task (no frame
    # message in between): the bands change the chart's pixels
    deadline = time.monotonic() + 15.0
    while True:  # a frame can land between the grabs on a loaded machine: measure again
        diff = page.evaluate(DIFF_JS)
        if diff["changed"] > 50 or time.monotonic() > deadline:
            break
        page.wait_for_timeout(200)  # polling with a deadline
    assert diff["bandsHidden"] == 0 and diff["bandsShown"] > 0, diff
    assert diff["changed"] > 50, diff
    chart.screenshot(path=str(artifacts / "cf-chart-bands.png"))
    # runs of known intervals, gaps where unknown
    runs = module(page, "/js/charts.js", """[
      m.intervalRuns([0.1, 0.1, null, 0.2, undefined, 0.3], [0.2, 0.2, null, 0.3, 0.4, 0.5]),
      m.intervalRuns([], []), m.intervalRuns([null], [null]), m.intervalRuns([NaN, 1], [1, 2])]""")
    assert runs == [[[0, 1], [3, 3], [5, 5]], [], [], [[1, 1]]], runs
    assert session.console.errors == []


def test_the_whisker_spans_the_arrow_lengths_of_the_interval(dashboard):
    page = dashboard("viewer").page
    got = module(page, "/js/liveview.js", """({
      span: m.whiskerSpanPx(1.25, 5, 5), swapped: m.whiskerSpanPx(5, 1.25, 5),
      lengths: [m.arrowLengthPx(1.25, 5), m.arrowLengthPx(5, 5)],
      zero: m.whiskerSpanPx(0, 0, 5), negative: m.whiskerSpanPx(-1, 1.25, 5),
      unknown: [m.whiskerSpanPx(null, 1, 5), m.whiskerSpanPx(1, null, 5),
                m.whiskerSpanPx(undefined, undefined, 5), m.whiskerSpanPx(NaN, 1, 5)] })""")
    assert got["span"] == [52, 90] and got["span"] == got["lengths"], got
    assert got["swapped"] == [52, 90], got
    assert got["zero"] == [14, 14] and got["negative"] == [14, 52], got
    assert got["unknown"] == [None, None, None, None], got


def test_the_live_view_draws_a_whisker_per_known_interval(dashboard, service: Service,
                                                           artifacts):
    session: Session = dashboard("viewer")
    page = session.page
    with_contacts(service, page)
    page.wait_for_function(
        """() => { const c = document.querySelector('[data-testid=live-canvas]');
          const f = window.lumenforce.lastFrame;
          const known = f.contacts.filter((k) => k.x_mm != null && k.f_N != null
            && Number.isFinite(k.f_lo_N) && Number.isFinite(k.f_hi_N)).length;
          return known > 0 && Number(c.dataset.whiskers) === known; }""", timeout=10_000)
    page.get_by_test_id("live-canvas").screenshot(path=str(artifacts / "live-whiskers.png"))
    # a frame recorded before the intervals (no f_lo_N keys) and one with unknown intervals
    # draw their arrows without whiskers, and without errors
    got = page.evaluate("""async () => {
      const m = await import('/js/liveview.js');
      const canvas = document.createElement('canvas');
      canvas.style.cssText = 'position:fixed;left:0;top:0;width:400px;height:300px';
      document.body.append(canvas);
      const view = new m.LiveView(canvas);
      view.setConnected(true); view.setLimit(5);
      const contact = {id: 1, x_mm: 50, y_mm: 40, fx_N: 0.3, fy_N: -0.2, f_N: 0.36, s_mm: 100};
      const base = {type: 'frame', frame: 7, t_s: 1.0, status: 'ok',
                    centerline_mm: [[0, 0], [50, 40]],
                    tip_mm: [50, 40], max_f_N: 0.36, stress_MPa: []};
      const out = {};
      view.setFrame({...base, contacts: [contact]}); view.render();
      out.old = canvas.dataset.whiskers;
      view.setFrame({...base, contacts: [{...contact, f_lo_N: null, f_hi_N: null}],
                     max_f_lo_N: null, max_f_hi_N: null}); view.render();
      out.unknown = canvas.dataset.whiskers;
      view.setFrame({...base, contacts: [{...contact, f_lo_N: 0.3, f_hi_N: 0.45}],
                     max_f_lo_N: 0.3, max_f_hi_N: 0.45}); view.render();
      out.known = canvas.dataset.whiskers;
      canvas.remove();
      return out;
    }""")
    assert got == {"old": "0", "unknown": "0", "known": "1"}, got
    assert session.console.errors == []


def test_the_replay_draws_the_whiskers_and_the_band(dashboard, service: Service, artifacts):
    service.insertion_between(90.0, 200.0)  # contacts in every frame
    op = service.api("operator")
    trial = op.post("/api/trials", json={"target": "RCCA", "guidewire": "stiff-035",
                                         "operator": "interval test"}).json()
    assert op.post(f"/api/trials/{trial['id']}/start").status_code == 200
    service.jog_for(1.5, 0.0, 60.0)  # a short trial with contacts
    assert op.post(f"/api/trials/{trial['id']}/stop").status_code == 200
    replay = service.api("viewer").get(f"/api/trials/{trial['id']}/replay").json()
    frames = replay["frames"]
    assert frames, replay
    with_interval = [i for i, f in enumerate(frames) if f.get("contacts")
                     and f.get("max_f_lo_N") is not None and f.get("max_f_hi_N") is not None]
    assert with_interval, "no recorded frame carries an interval"
    session: Session = dashboard("viewer")
    page = session.page
    button = page.locator(f'[data-testid="trial-row"][data-trial-id="{trial["id"]}"]'
                          ).get_by_test_id("replay-open")
    panel = open_replay(page, button)
    page.wait_for_function(
        "() => document.querySelector('[data-testid=replay-panel]').dataset.loaded === 'true'",
        timeout=20_000)
    # scrub to a frame with an interval: its arrows have whiskers, the chart has the band
    target = with_interval[len(with_interval) // 2]
    scrub = page.get_by_test_id("replay-scrub")
    scrub.evaluate("(el, v) => { el.value = String(v);"
                   " el.dispatchEvent(new Event('input', {bubbles: true})); }", target)
    page.wait_for_function(
        f"() => document.querySelector('[data-testid=replay-panel]').dataset.frame"
        f" === '{frames[target]['frame']}'", timeout=10_000)
    page.wait_for_function(
        "() => Number(document.querySelector('[data-testid=replay-canvas]').dataset.whiskers) > 0"
        " && Number(document.querySelector('[data-testid=replay-chart]').dataset.bands) > 0",
        timeout=10_000)
    assert "90 %" in page.get_by_test_id("replay-time").inner_text()
    panel.screenshot(path=str(artifacts / "replay-intervals.png"))
    assert session.console.errors == []

"""Browser tests of the dashboard: one `lumenforce serve` (the digital twin, a smaller camera
to keep CI fast) for the whole session, and Debian's Chromium driven by Playwright.

The service runs as a real child process on a free port with a temporary data_dir and known
role tokens (as in tests/service/test_serve_crash.py): stdout discarded, stderr to a log file
(no pipe left open to fill up), SIGINT at the end and a kill if it does not stop in time.
Chromium is the system one (`/usr/bin/chromium`, no browser download): without it the browser
tests skip, except under CI=true where a missing browser is a failure.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest

from lumenforce.service.process import free_port

CHROMIUM = Path("/usr/bin/chromium")
REPO = Path(__file__).resolve().parents[2]
ARTIFACTS = REPO / "test-artifacts"
TOKENS = {"viewer": "viewer-token-f2-0123456789",
          "operator": "operator-token-f2-0123456789",
          "researcher": "researcher-token-f2-0123456789"}
VIEWPORT = {"width": 1600, "height": 1000}


@dataclass
class Service:
    """The running `lumenforce serve`: its base URL, its log, and REST clients per role."""

    port: int
    log: Path
    proc: subprocess.Popen[str]
    clients: dict[str, httpx.Client] = field(default_factory=dict)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def api(self, role: str) -> httpx.Client:
        if role not in self.clients:
            self.clients[role] = httpx.Client(
                base_url=self.url, timeout=10.0,
                headers={"Authorization": f"Bearer {TOKENS[role]}"})
        return self.clients[role]

    def robot(self) -> dict[str, Any]:
        response = self.api("viewer").get("/api/robot")
        response.raise_for_status()
        return response.json()

    def settle_robot(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """Stop the robot (any jog lapses) and wait until it stands still."""
        self.api("viewer").post("/api/robot/stop").raise_for_status()
        deadline = time.monotonic() + timeout_s
        while True:
            state = self.robot()
            if abs(state["insertion_mm_s"]) < 1e-3 and abs(state["rotation_deg_s"]) < 1e-3:
                return state
            if time.monotonic() > deadline:
                pytest.fail(f"the robot did not come to rest: {state}")
            time.sleep(0.05)  # polling with a deadline

    def jog_for(self, seconds: float, insertion_mm_s: float, rotation_deg_s: float = 0.0
                ) -> dict[str, Any]:
        """Jog over REST as the operator for `seconds`, renewing the deadman every 0.1 s;
        then stop and wait for rest. The robot's state at rest."""
        op = self.api("operator")
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            op.post("/api/robot/jog", json={"insertion_mm_s": insertion_mm_s,
                                            "rotation_deg_s": rotation_deg_s})
            time.sleep(0.1)  # the dashboard's renewal cadence
        return self.settle_robot()

    def insertion_between(self, lo_mm: float, hi_mm: float) -> dict[str, Any]:
        """Bring the wire's insertion into [lo_mm, hi_mm] over REST (at 20 mm/s)."""
        state = self.settle_robot()
        for _ in range(40):
            x = state["insertion_mm"]
            if lo_mm <= x <= hi_mm:
                return state
            target = 0.5 * (lo_mm + hi_mm)
            speed = 20.0 if target > x else -20.0
            state = self.jog_for(min(abs(target - x) / 20.0, 2.0), speed)
        pytest.fail(f"could not bring the insertion into [{lo_mm}, {hi_mm}] mm: {state}")

    def set_safety(self, cf_limit_N: float, stop_on_limit: bool) -> None:
        self.api("operator").put("/api/config/safety", json={
            "cf_limit_N": cf_limit_N, "stop_on_limit": stop_on_limit}).raise_for_status()

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""


def _rig(directory: Path, port: int) -> Path:
    path = directory / "rig.toml"
    # A smaller twin keeps the 2-core CI machine responsive: 0.4 mm/px (a smaller image)
    # still exercises every message type and the render loop; a tare (the F/T tare button,
    # each trial's start) averages the sensor for 0.2 s instead of the default 1 s.
    path.write_text(f"""
[server]
port = {port}
data_dir = "{directory / 'data'}"
[camera]
fps = 30
[simulation]
mm_per_px = 0.4
[safety]
cf_limit_N = 5.0
stop_on_limit = true
[ft_sensor]
tare_s = 0.2
[auth]
viewer_token = "{TOKENS['viewer']}"
operator_token = "{TOKENS['operator']}"
researcher_token = "{TOKENS['researcher']}"
""")
    return path


def _wait_up(service: Service, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    client = service.api("viewer")
    while time.monotonic() < deadline:
        if service.proc.poll() is not None:
            pytest.fail(f"serve exited with {service.proc.returncode}: {service.log_text()}")
        try:
            health = client.get("/api/health")
            if health.status_code == 200 and health.json()["loop"]["frames"] > 5:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.3)  # polling with a deadline
    pytest.fail(f"serve did not come up in {timeout_s:g} s: {service.log_text()}")


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)


@pytest.fixture(scope="package")
def chromium_path() -> Path:
    if not CHROMIUM.is_file() or not os.access(CHROMIUM, os.X_OK):
        message = (f"{CHROMIUM} is missing: the browser tests need Debian's Chromium "
                   "(apt-get install chromium; no browser is downloaded)")
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return CHROMIUM


@pytest.fixture(scope="package")
def service(tmp_path_factory: pytest.TempPathFactory, chromium_path: Path) -> Iterator[Service]:
    """`lumenforce serve --config RIG.toml` on the twin (started only when Chromium is there)."""
    directory = tmp_path_factory.mktemp("serve")
    port = free_port()
    rig = _rig(directory, port)
    log = directory / "serve.log"
    with log.open("a") as stream:  # the child keeps its own descriptor
        proc = subprocess.Popen([sys.executable, "-m", "lumenforce", "serve", "--config",
                                 str(rig)], stdout=subprocess.DEVNULL, stderr=stream,
                                text=True, cwd=directory,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
    svc = Service(port=port, log=log, proc=proc)
    try:
        _wait_up(svc)
        index = httpx.get(f"{svc.url}/", timeout=10.0)
        if index.status_code != 200 or "<html" not in index.text.lower():
            pytest.fail(f"the service does not serve the dashboard at /: {index.status_code}")
        yield svc
    finally:
        for client in svc.clients.values():
            client.close()
        _stop(proc)


@pytest.fixture(scope="package")
def browser(chromium_path: Path) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        chromium = pw.chromium.launch(
            executable_path=str(chromium_path), headless=True,
            # no GPU in CI; keep timers running in a background tab
            args=["--disable-gpu", "--disable-background-timer-throttling",
                  "--disable-renderer-backgrounding",
                  "--disable-backgrounding-occluded-windows"])
        try:
            yield chromium
        finally:
            chromium.close()


@dataclass
class Console:
    """Console messages of type error and uncaught page errors seen by a page."""

    errors: list[str] = field(default_factory=list)

    def attach(self, page: Any) -> None:
        page.on("console", lambda msg: self.errors.append(f"console.{msg.type}: {msg.text}")
                if msg.type == "error" else None)
        page.on("pageerror", lambda exc: self.errors.append(f"pageerror: {exc}"))


@dataclass
class Session:
    """A browser context and page signed in with one role's token."""

    context: Any
    page: Any
    console: Console
    role: str


def hook_state(page: Any) -> Any:
    """window.lumenforce without its arrays (for failure messages)."""
    return page.evaluate("""() => { const l = window.lumenforce; if (!l) return null;
      return {connected: l.connected, role: l.role, framesPainted: l.framesPainted,
              lastFrame: l.lastFrame ? l.lastFrame.frame : null}; }""")


def wait_signed_in(page: Any, role: str, timeout_ms: float = 20_000,
                   console: Console | None = None) -> None:
    """Until window.lumenforce says this role is signed in and the websocket is up."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        page.wait_for_function(
            "() => window.lumenforce && window.lumenforce.connected === true"
            f" && window.lumenforce.role === {json.dumps(role)}", timeout=timeout_ms)
    except PlaywrightTimeout:
        pytest.fail(f"not signed in as {role} after {timeout_ms / 1000:g} s: "
                    f"window.lumenforce = {hook_state(page)}, url {page.url}, "
                    f"errors {console.errors if console else '?'}")


def open_replay(page: Any, button: Any, timeout_s: float = 10.0) -> Any:
    """Click a trial row's replay-open button once the list shows the trial stopped (it is
    disabled until then); the replay panel, visible."""
    button.wait_for(timeout=timeout_s * 1000)
    deadline = time.monotonic() + timeout_s
    while button.is_disabled():  # the list refreshes: now stopped
        assert time.monotonic() < deadline, "replay stays disabled for a stopped trial"
        page.wait_for_timeout(100)  # polling with a deadline
    button.click()
    panel = page.get_by_test_id("replay-panel")
    panel.wait_for(state="visible", timeout=timeout_s * 1000)
    return panel


def open_dashboard(browser: Any, service: Service, role: str | None,
                   before_goto: Callable[[Any], None] | None = None,
                   **context_options: Any) -> Session:
    """A new context and page opened at /?token=TOKEN, waiting for the sign-in to finish
    (window.lumenforce.role set and the websocket connected); role None opens / signed out.
    before_goto(page) runs first (e.g. to route the websocket)."""
    context = browser.new_context(viewport=VIEWPORT, accept_downloads=True, **context_options)
    page = context.new_page()
    console = Console()
    console.attach(page)
    if before_goto is not None:
        before_goto(page)
    if role is None:
        page.goto(f"{service.url}/")
    else:
        page.goto(f"{service.url}/?token={TOKENS[role]}")
        wait_signed_in(page, role, console=console)
    return Session(context=context, page=page, console=console, role=role or "")


@pytest.fixture
def dashboard(browser: Any, service: Service) -> Iterator[Any]:
    """A factory of signed-in dashboards (closed at the end of the test)."""
    sessions: list[Session] = []

    def make(role: str | None = "operator", **options: Any) -> Session:
        session = open_dashboard(browser, service, role, **options)
        sessions.append(session)
        return session

    yield make
    for session in sessions:
        with contextlib.suppress(Exception):
            session.context.close()


@pytest.fixture(scope="package")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


MEASURED: dict[str, Any] = {}
"""The frame-to-paint measurement of this session (printed in the terminal summary)."""


@pytest.fixture(scope="package")
def frame_to_paint(artifacts: Path) -> Iterator[dict[str, Any]]:
    """Collects the frame-to-paint measurement; written to test-artifacts/frame_to_paint.json
    and printed in pytest's terminal summary."""
    yield MEASURED
    if MEASURED:
        (artifacts / "frame_to_paint.json").write_text(json.dumps(MEASURED, indent=2) + "\n")


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if MEASURED:
        terminalreporter.write_sep("-", "dashboard frame-to-paint (browser)")
        terminalreporter.write_line(json.dumps(MEASURED))


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    k = (len(ordered) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (k - lo)


def summary(values: list[float]) -> dict[str, float]:
    return {"n": len(values), "median_ms": round(statistics.median(values), 3),
            "p95_ms": round(percentile(values, 0.95), 3), "max_ms": round(max(values), 3)}

"""The e-stop, stop and deadman share nothing that can block with configuration, storage or
analysis: with every other route stuck (each holding a worker thread until the test lets go,
more of them than the thread pool has) they still act within 100 ms (median of repeats, a
real uvicorn server, requests over TCP)."""

from __future__ import annotations

import statistics
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from lumenforce.service.runtime import Runtime, RuntimeStateError
from lumenforce.service.storage.store import TrialStore

from .api.conftest import make_runtime, served

STUCK_REQUESTS = 60  # more than the 40 worker threads of the server's pool


class Gate:
    """Routes that enter here wait until the test opens the gate."""

    def __init__(self) -> None:
        self.open = threading.Event()
        self.entered = 0
        self._lock = threading.Lock()

    def wait(self, *_: Any, **__: Any) -> Any:
        with self._lock:
            self.entered += 1
        self.open.wait(120.0)
        raise RuntimeStateError("released by the test")


@pytest.fixture
def stuck_service(tmp_path, monkeypatch) -> Iterator[tuple[Runtime, str, Gate]]:
    runtime = make_runtime(tmp_path)
    gate = Gate()
    # configuration, trials, storage and the roadmap: every way into them blocks
    for name in ("set_segmentation", "set_calibration", "set_builtin_guidewire",
                 "recapture_roadmap", "start_trial", "stop_trial", "set_safety"):
        monkeypatch.setattr(runtime, name, gate.wait)
    for name in ("list_trials", "get_trial", "create_trial", "summary", "csv_lines",
                 "report_by_target", "delete_trial"):
        monkeypatch.setattr(TrialStore, name, gate.wait)
    with served(runtime) as url:
        try:
            yield runtime, url, gate
        finally:
            gate.open.set()  # before the server stops: its stuck routes return


def _flood(base: str, token: str, gate: Gate) -> list[threading.Thread]:
    """STUCK_REQUESTS requests to stuck routes, until the server's pool is used up."""
    h = {"Authorization": f"Bearer {token}"}
    calls = [("PUT", "/api/config/segmentation", {"contact_distance_px": 3.0}),
             ("PUT", "/api/config/calibration", {"mm_per_px": 0.4}),
             ("POST", "/api/config/roadmap", None), ("GET", "/api/trials", None),
             ("POST", "/api/trials/1/start", None), ("GET", "/api/trials/1/frames.csv", None),
             ("PUT", "/api/config/safety", {"cf_limit_N": 0.3, "stop_on_limit": True}),
             ("GET", "/api/reports/by-target", None)]

    def one(k: int) -> None:
        method, path, body = calls[k % len(calls)]
        try:
            httpx.request(method, base + path, json=body, headers=h, timeout=150)
        except httpx.HTTPError:
            pass

    threads = [threading.Thread(target=one, args=(k,), daemon=True)
               for k in range(STUCK_REQUESTS)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 60
    while gate.entered < 40:  # the pool's threads are all stuck now
        assert time.monotonic() < deadline, f"only {gate.entered} requests got stuck"
        time.sleep(0.01)  # polling with a deadline
    return threads


def _moving(runtime: Runtime) -> None:
    runtime.jog.reset()
    runtime.jog.jog(-4.0, 30.0)  # retraction and rotation: allowed whatever the forces
    deadline = time.monotonic() + 30
    while runtime.robot.telemetry().rotation_deg_s == 0.0:
        assert time.monotonic() < deadline, "the robot did not start moving"
        time.sleep(0.005)  # polling with a deadline


def test_estop_stop_and_deadman_act_while_every_other_route_is_stuck(stuck_service):
    runtime, base, gate = stuck_service
    tokens = runtime.tokens
    threads = _flood(base, tokens.token("operator"), gate)
    viewer = {"Authorization": f"Bearer {tokens.token('viewer')}"}
    with httpx.Client(base_url=base, headers=viewer, timeout=10) as client:
        assert client.get("/api/health").status_code == 200  # connected; answers while stuck
        estop_s, stop_s = [], []
        for _ in range(5):
            _moving(runtime)
            t0 = time.perf_counter()
            answer = client.post("/api/robot/estop")
            estop_s.append(time.perf_counter() - t0)
            assert answer.status_code == 200 and answer.json()["estop"] is True, answer.text
            assert runtime.jog.state().estop
            # the robot itself is latched: it refuses commands until reset
            assert runtime.robot.telemetry().state in ("estop", "fault", "stopped", "idle")
            _moving(runtime)
            t0 = time.perf_counter()
            answer = client.post("/api/robot/stop")
            stop_s.append(time.perf_counter() - t0)
            assert answer.status_code == 200 and answer.json()["jog_active"] is False
            assert runtime.jog.state().command_insertion_mm_s == 0.0
        # the deadman: a jog that is not renewed is stopped 0.3 s later by its own thread
        lapse_s = []
        for _ in range(3):
            _moving(runtime)
            renewed = time.perf_counter()
            runtime.jog.jog(-4.0, 30.0)
            before = runtime.jog.lapses
            while runtime.jog.lapses == before:
                assert time.perf_counter() - renewed < 10, "the deadman never lapsed"
                time.sleep(0.002)  # polling with a deadline
            lapse_s.append(time.perf_counter() - renewed - runtime.jog.deadman_s)
            assert not runtime.jog.state().jog_active
        assert gate.entered >= 40 and not gate.open.is_set()  # all of it while stuck
    gate.open.set()
    for t in threads:
        t.join(150)
    print(f"e-stop {statistics.median(estop_s) * 1e3:.1f} ms, stop "
          f"{statistics.median(stop_s) * 1e3:.1f} ms, deadman late by "
          f"{statistics.median(lapse_s) * 1e3:.1f} ms (medians)")
    assert statistics.median(estop_s) < 0.1, estop_s
    assert statistics.median(stop_s) < 0.1, stop_s
    assert min(lapse_s) >= -0.001  # never early
    assert statistics.median(lapse_s) < 0.1, lapse_s

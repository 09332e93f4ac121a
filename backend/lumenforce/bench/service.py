"""`lumenforce bench service`: does the live service keep up with the camera, with 20 clients?

The digital twin at 30 FPS and 1080p (the default rig), the robot pushing the wire back and
forth (10 mm/s, turning 30 deg/s) between 80 and 200 mm. Websocket clients (in a child
process of their own, as browsers are elsewhere) receive the live messages; the
frame-to-delivery latency of every frame message is the client's receive time minus the
frame's captured_unix_s (when the camera made the frame available).

Each round measures three windows: no client, one client, N clients (interleaved rounds, so
a drift of a shared machine hits all alike). The loop rate is the analysed-frame count over
REST (/api/health) across a window, the same with and without clients. Targets (issue 15),
on ratios that carry to another machine: the loop rate with N clients >= 95 % of the rate
with none, and p99 with N clients <= 1.5x p99 with one; on the reference machine also p50
<= 15 ms, p99 <= 40 ms and the camera's full rate. The run's 5x5 blur of a 1080p frame is
printed beside them for scale.

url=None starts `lumenforce serve` on the twin in a child process (the whole service: FastAPI
on uvicorn, the loop, the analysis process, the twin's worker) and an operator thread holds
the jog over REST; url="ws://host:port/ws/live?token=..." measures a running service.
"""

from __future__ import annotations

import asyncio
import json
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

import cv2
import httpx
import numpy as np

from ..service.process import ServeProcess

P50_TARGET_MS = 15.0
P99_TARGET_MS = 40.0
LOOP_RATIO_TARGET = 0.95  # the loop rate with N clients against the rate with none
P99_RATIO_TARGET = 1.5  # p99 with N clients against p99 with one


class _Clients:
    """n websocket clients in a child process (own interpreter and GIL, as browsers are
    elsewhere); `take()` gives the per-frame latencies (ms) received since the last take."""

    def __init__(self, url: str, n: int, duration_s: float) -> None:
        self.url, self.n, self.duration_s = url, n, duration_s
        self._lines: list[str] = []
        self._proc: subprocess.Popen[str] | None = None
        self._reader: threading.Thread | None = None
        self._lock = threading.Lock()

    def start(self, timeout_s: float = 20.0) -> None:
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "lumenforce.bench.service", self.url, str(self.n),
             str(self.duration_s)], stdout=subprocess.PIPE, text=True)
        assert self._proc.stdout is not None
        first = self._proc.stdout.readline().strip()
        if first != "connected":
            self._proc.kill()
            self._proc.wait(5.0)
            self._proc.stdout.close()
            raise RuntimeError(f"the {self.n} bench clients could not connect to {self.url}: "
                               f"{first or 'no answer'}")
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None
        for line in self._proc.stdout:
            with self._lock:
                self._lines.append(line)

    def take(self) -> list[float]:
        with self._lock:
            lines, self._lines = self._lines, []
        out: list[float] = []
        for line in lines:
            if line.strip():
                out.extend(float(v) for v in line.split())
        return out

    def stop(self) -> None:
        if self._proc is None:
            return
        if self._proc.poll() is None:
            self._proc.terminate()
            self._proc.wait(5.0)
        if self._reader is not None:
            self._reader.join(2.0)
        if self._proc.stdout is not None:
            self._proc.stdout.close()


async def _client_swarm(url: str, n: int, duration_s: float) -> None:
    """The child process: n clients; prints "connected", then every 0.5 s one line of
    latencies (ms). Each client parses the frame and health messages, as a browser does."""
    from websockets.asyncio.client import connect

    latencies: list[float] = []
    end = time.monotonic() + duration_s

    async def client(ready: asyncio.Event, count: list[int]) -> None:
        async with connect(url, max_size=None) as ws:
            count[0] += 1
            if count[0] == n:
                ready.set()

            async def close_at_end() -> None:
                await asyncio.sleep(max(0.0, end - time.monotonic()))
                await ws.close()

            closer = asyncio.create_task(close_at_end())
            try:
                async for raw in ws:  # a browser parses what it draws: frames and health
                    now = time.time()
                    head = raw[:40] if isinstance(raw, str) else ""
                    if '"frame"' in head:
                        message = json.loads(raw)
                        if message.get("captured_unix_s"):
                            latencies.append(1e3 * (now - message["captured_unix_s"]))
                    elif '"health"' in head:
                        json.loads(raw)
            finally:
                closer.cancel()

    async def report(ready: asyncio.Event) -> None:
        await ready.wait()
        print("connected", flush=True)
        while time.monotonic() < end:
            await asyncio.sleep(0.5)
            chunk = " ".join(f"{v:.3f}" for v in latencies)
            latencies.clear()
            print(chunk, flush=True)

    ready, count = asyncio.Event(), [0]
    tasks = [asyncio.create_task(client(ready, count)) for _ in range(n)]
    reporter = asyncio.create_task(report(ready))
    done, _ = await asyncio.wait([*tasks, reporter], return_when=asyncio.FIRST_EXCEPTION)
    for task in done:
        if task.exception() is not None:
            print(f"error: {task.exception()}", flush=True)
            return
    await asyncio.gather(*tasks, reporter)


def _drive(service: ServeProcess, stop: threading.Event, insertion_mm_s: float,
           rotation_deg_s: float, lo_mm: float = 80.0, hi_mm: float = 200.0) -> None:
    """The operator: holds the jog (renewed every 0.1 s) pushing the wire back and forth
    between lo_mm and hi_mm, turning it, until stop."""
    direction = 1.0
    with service.client("operator") as operator:
        while not stop.is_set():
            robot = operator.get("/api/robot").json()
            if direction > 0 and (robot["insertion_mm"] >= hi_mm or robot["state"] == "limit"):
                direction = -1.0
            elif direction < 0 and robot["insertion_mm"] <= lo_mm:
                direction = 1.0
            operator.post("/api/robot/jog", json={"insertion_mm_s": direction * insertion_mm_s,
                                                  "rotation_deg_s": direction * rotation_deg_s})
            stop.wait(0.1)
        operator.post("/api/robot/stop")


def _p(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def _health_url(ws_url: str) -> tuple[str, dict[str, str]]:
    """/api/health of the service behind a ws://host:port/ws/live?token=... URL, and the
    token as its bearer header."""
    parts = urlsplit(ws_url)
    token = parse_qs(parts.query).get("token", [""])[0]
    scheme = "https" if parts.scheme == "wss" else "http"
    return (f"{scheme}://{parts.netloc}/api/health",
            {"Authorization": f"Bearer {token}"} if token else {})


class _LoopCounter:
    """The loop's analysed-frame count over REST (/api/health): the rate of a window without
    any websocket client, measured the same way as with them."""

    def __init__(self, ws_url: str) -> None:
        self.url, self.headers = _health_url(ws_url)
        self.camera_fps: float | None = None

    def sample(self) -> tuple[float, float, float]:
        """(monotonic s, analysed frames, dropped frames) now."""
        loop = httpx.get(self.url, headers=self.headers, timeout=10.0).json()["loop"]
        self.camera_fps = loop.get("camera_fps") or self.camera_fps
        return time.monotonic(), float(loop["frames"]), float(loop.get("dropped_frames", 0))


def _blur_ms(repeats: int = 30) -> float:
    """The reference operation of this run: a 5x5 Gaussian blur of a 1080p frame (median)."""
    frame = np.random.default_rng(0).integers(0, 255, (1080, 1920), dtype=np.uint8)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        cv2.GaussianBlur(frame, (5, 5), 0)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _window(target: str, counter: _LoopCounter, clients: int, seconds: float,
            warmup_s: float) -> dict[str, float]:
    """One measured window with `clients` websocket clients (0: none, the loop's own rate)."""
    swarm = None
    try:
        if clients:
            swarm = _Clients(target, clients, warmup_s + seconds + 10.0)
            swarm.start()
        time.sleep(warmup_s)  # connections settle (the cadence of the measurement)
        if swarm is not None:
            swarm.take()
        t0, frames0, dropped0 = counter.sample()
        time.sleep(seconds)  # the measured window
        t1, frames1, dropped1 = counter.sample()
        latencies = swarm.take() if swarm is not None else []
    finally:
        if swarm is not None:
            swarm.stop()
    return {"loop_fps": (frames1 - frames0) / (t1 - t0), "dropped_frames": dropped1 - dropped0,
            "p50_ms": _p(latencies, 50), "p99_ms": _p(latencies, 99),
            "deliveries": float(len(latencies))}


def run_service_bench(echo: Callable[[str], None] = print, seconds: float = 10.0,
                      clients: int = 20, url: str | None = None, *, repeats: int = 3,
                      warmup_s: float = 3.0, insertion_mm_s: float = 10.0,
                      rotation_deg_s: float = 30.0, lo_start_mm: float = 80.0
                      ) -> dict[str, Any]:
    """Run the benchmark: `repeats` rounds, each a window with no client, one client and
    `clients` clients (interleaved, so a drift of the machine hits all three alike). Returns
    the medians per client count ("by_clients"), the N-client figures at the top level
    (p50_ms, p99_ms, loop_fps, dropped_frames, deliveries), the ratios the targets are on
    (loop_ratio: loop rate with N clients / with none; p99_ratio: p99 with N / with one),
    the 5x5 blur of a 1080p frame of the same run (blur_ms) and meets_targets.
    url=None starts `lumenforce serve` on the twin and drives its robot over REST until the
    wire is lo_start_mm in (then back and forth); a url measures a running service."""
    if repeats < 1 or seconds <= 0 or clients < 1:
        raise ValueError(f"repeats, seconds and clients must be positive, got {repeats}, "
                         f"{seconds}, {clients}")
    stack: list[Callable[[], None]] = []
    counts = sorted({0, 1, clients})
    runs: dict[int, list[dict[str, float]]] = {n: [] for n in counts}
    try:
        if url is None:
            echo("starting lumenforce serve on the digital twin (1080p, 30 FPS) ...")
            folder = tempfile.TemporaryDirectory(prefix="lumenforce-bench-")
            stack.append(folder.cleanup)
            service = ServeProcess(Path(folder.name))
            service.start()
            stack.append(service.stop)
            stop_drive = threading.Event()
            driver = threading.Thread(target=_drive, args=(service, stop_drive,
                                                           insertion_mm_s, rotation_deg_s),
                                      daemon=True)
            driver.start()
            stack.append(driver.join)
            stack.append(stop_drive.set)
            target = service.ws_url
            # the wire into view before the clients measure
            deadline = time.monotonic() + 60.0
            with service.client("viewer") as viewer:
                while (viewer.get("/api/robot").json()["insertion_mm"] < lo_start_mm
                       and time.monotonic() < deadline):
                    time.sleep(0.5)  # polling with a deadline
        else:
            target = url
        counter = _LoopCounter(target)
        blur_ms = _blur_ms()
        echo(f"measuring {repeats} rounds of {seconds:g} s windows with {counts} websocket "
             f"clients on {target} (5x5 blur of a 1080p frame here: {blur_ms:.2f} ms)")
        for k in range(repeats):
            for n in counts:
                window = _window(target, counter, n, seconds, warmup_s)
                runs[n].append(window)
                latency = (f"latency p50 {window['p50_ms']:.1f} ms, p99 "
                           f"{window['p99_ms']:.1f} ms, " if n else "")
                echo(f"round {k + 1}/{repeats}, {n:2d} clients: {latency}loop "
                     f"{window['loop_fps']:.1f} FPS, {int(window['dropped_frames'])} frames "
                     f"dropped, {int(window['deliveries'])} frame deliveries")
    finally:
        for closer in reversed(stack):
            closer()
    by_clients = {n: {key: statistics.median(w[key] for w in windows) for key in windows[0]}
                  for n, windows in runs.items()}
    camera_fps = counter.camera_fps
    result: dict[str, Any] = dict(by_clients[clients])
    result.update({"by_clients": by_clients, "clients": clients, "camera_fps": camera_fps,
                   "seconds": seconds, "repeats": repeats, "url": url, "blur_ms": blur_ms,
                   "loop_ratio": by_clients[clients]["loop_fps"] / by_clients[0]["loop_fps"]
                   if by_clients[0]["loop_fps"] > 0 else float("nan"),
                   "p99_ratio": by_clients[clients]["p99_ms"] / by_clients[1]["p99_ms"]})
    ratios_met = (result["loop_ratio"] >= LOOP_RATIO_TARGET
                  and result["p99_ratio"] <= P99_RATIO_TARGET)
    absolute_met = (result["p50_ms"] <= P50_TARGET_MS and result["p99_ms"] <= P99_TARGET_MS
                    and camera_fps is not None
                    and result["loop_fps"] >= 0.95 * float(camera_fps))
    result["ratios_met"] = bool(ratios_met)
    result["meets_targets"] = bool(ratios_met and absolute_met)
    for n in counts:
        row = by_clients[n]
        latency = (f", latency p50 {row['p50_ms']:.1f} ms, p99 {row['p99_ms']:.1f} ms"
                   if n else "")
        echo(f"median of {repeats}, {n:2d} clients: loop {row['loop_fps']:.1f} FPS of camera "
             f"{camera_fps if camera_fps is not None else float('nan'):.1f}{latency}")
    echo(f"ratios: loop with {clients} clients / with none {result['loop_ratio']:.2f} (target "
         f">= {LOOP_RATIO_TARGET:g}), p99 with {clients} / with 1 {result['p99_ratio']:.2f} "
         f"(target <= {P99_RATIO_TARGET:g}): {'met' if ratios_met else 'NOT met'}")
    echo(f"absolute, this machine (blur {blur_ms:.2f} ms): p50 {result['p50_ms']:.1f} ms "
         f"(target <= {P50_TARGET_MS:g}), p99 {result['p99_ms']:.1f} ms (target <= "
         f"{P99_TARGET_MS:g}), loop {result['loop_fps']:.1f} FPS (target: the camera's): "
         f"{'met' if absolute_met else 'NOT met'}")
    return result


if __name__ == "__main__":  # the clients' child process: URL N DURATION_S
    asyncio.run(_client_swarm(sys.argv[1], int(sys.argv[2]), float(sys.argv[3])))

"""`lumenforce bench service`: does the live service keep up with the camera, with 20 clients?

The digital twin at 30 FPS and 1080p (the default rig), the robot pushing the wire back and
forth (10 mm/s, turning 30 deg/s) between 80 and 200 mm. Websocket clients (in a child
process of their own, as browsers are elsewhere) receive the live messages; the
frame-to-delivery latency of every frame message is the client's receive time minus the
frame's captured_unix_s (when the camera made the frame available). Targets (issue 5): p50
<= 15 ms, p99 <= 40 ms, loop rate = camera rate.

url=None starts `lumenforce serve` on the twin in a child process (the whole service: FastAPI
on uvicorn, the loop, the twin's worker) and an operator thread holds the jog over REST;
url="ws://host:port/ws/live?token=..." measures a running service instead. The loop rate
comes from the service's "health" messages. Each of `repeats` windows of `seconds` gives
p50/p99; the report is their median.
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

import numpy as np

from ..service.process import ServeProcess

P50_TARGET_MS = 15.0
P99_TARGET_MS = 40.0


class _Clients:
    """n websocket clients in a child process (own interpreter and GIL, as browsers are
    elsewhere); `take()` gives the per-frame latencies (ms) received since the last take."""

    def __init__(self, url: str, n: int, duration_s: float) -> None:
        self.url, self.n, self.duration_s = url, n, duration_s
        self.health: dict[str, Any] | None = None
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
            if line.startswith("{"):
                self.health = json.loads(line)
            elif line.strip():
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
    latencies (ms) and the newest health message as JSON."""
    from websockets.asyncio.client import connect

    latencies: list[float] = []
    health: list[dict[str, Any]] = []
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
                        health[:] = [json.loads(raw)]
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
            if health:
                loop = dict(health[0].get("loop", {}))
                loop["at_unix_s"] = health[0].get("captured_unix_s")
                print(json.dumps(loop), flush=True)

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


def _loop_rates(before: dict[str, Any], after: dict[str, Any], clients: int, elapsed_s: float,
                latencies: list[float]) -> tuple[float, float]:
    """The loop's frame rate and dropped frames over a window, from two health messages (by
    their own capture stamps: health comes at ~1 Hz, a short window may see the same one
    twice); else the loop's own rate, else the deliveries per client."""
    have = all(d.get(k) is not None for d in (before, after) for k in ("frames", "at_unix_s"))
    if have and float(after["at_unix_s"]) > float(before["at_unix_s"]):
        span_s = float(after["at_unix_s"]) - float(before["at_unix_s"])
        return ((float(after["frames"]) - float(before["frames"])) / span_s,
                float(after.get("dropped_frames", 0)) - float(before.get("dropped_frames", 0)))
    fps = float(after.get("loop_fps") or len(latencies) / max(clients, 1) / elapsed_s)
    return fps, 0.0


def _p(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def run_service_bench(echo: Callable[[str], None] = print, seconds: float = 10.0,
                      clients: int = 20, url: str | None = None, *, repeats: int = 3,
                      warmup_s: float = 3.0, insertion_mm_s: float = 10.0,
                      rotation_deg_s: float = 30.0, lo_start_mm: float = 80.0
                      ) -> dict[str, Any]:
    """Run the benchmark; returns medians over `repeats` windows of latency p50/p99 (ms),
    loop and camera rates (frames/s), dropped frames and whether the targets are met.
    url=None starts `lumenforce serve` on the twin and drives its robot over REST until the
    wire is lo_start_mm in (then back and forth); a url measures a running service."""
    if repeats < 1 or seconds <= 0 or clients < 1:
        raise ValueError(f"repeats, seconds and clients must be positive, got {repeats}, "
                         f"{seconds}, {clients}")
    stack: list[Callable[[], None]] = []
    camera_fps = None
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
                    time.sleep(0.5)
        else:
            target = url
        echo(f"connecting {clients} websocket clients to {target} ...")
        swarm = _Clients(target, clients, warmup_s + repeats * seconds + 10.0)
        swarm.start()
        stack.append(swarm.stop)
        time.sleep(warmup_s)
        swarm.take()
        windows: list[dict[str, float]] = []
        for k in range(repeats):
            before = dict(swarm.health or {})
            t0 = time.monotonic()
            time.sleep(seconds)
            elapsed = time.monotonic() - t0
            lat = swarm.take()
            stats = swarm.health or {}
            camera_fps = stats.get("camera_fps", camera_fps)
            loop_fps, dropped = _loop_rates(before, stats, clients, elapsed, lat)
            window = {"p50_ms": _p(lat, 50), "p99_ms": _p(lat, 99), "loop_fps": loop_fps,
                      "dropped_frames": dropped, "deliveries": float(len(lat))}
            windows.append(window)
            echo(f"window {k + 1}/{repeats}: latency p50 {window['p50_ms']:.1f} ms, "
                 f"p99 {window['p99_ms']:.1f} ms, loop {loop_fps:.1f} FPS, "
                 f"{int(dropped)} frames dropped, {len(lat)} frame deliveries")
    finally:
        for closer in reversed(stack):
            closer()
    result: dict[str, Any] = {key: statistics.median(w[key] for w in windows)
                              for key in windows[0]}
    result.update({"clients": clients, "camera_fps": camera_fps, "seconds": seconds,
                   "repeats": repeats, "url": url})
    result["meets_targets"] = bool(
        result["p50_ms"] <= P50_TARGET_MS and result["p99_ms"] <= P99_TARGET_MS
        and camera_fps is not None and result["loop_fps"] >= 0.95 * float(camera_fps))
    echo(f"median of {repeats}: frame-to-client latency p50 {result['p50_ms']:.1f} ms "
         f"(target <= {P50_TARGET_MS:g}), p99 {result['p99_ms']:.1f} ms (target <= "
         f"{P99_TARGET_MS:g}); loop {result['loop_fps']:.1f} FPS vs camera "
         f"{camera_fps if camera_fps is not None else float('nan'):g} FPS with {clients} "
         f"clients: {'targets met' if result['meets_targets'] else 'targets NOT met'}")
    return result


if __name__ == "__main__":  # the clients' child process: URL N DURATION_S
    asyncio.run(_client_swarm(sys.argv[1], int(sys.argv[2]), float(sys.argv[3])))

"""`lumenforce bench service`: does the live service keep up with the camera, with 20 clients?

The digital twin at 30 FPS and 1080p (the default rig), the robot pushing the wire back and
forth (10 mm/s, turning 30 deg/s) between 80 and 200 mm. Websocket clients (in their own
thread and event loop) receive the live messages; the frame-to-delivery latency of every frame
message is the client's receive time minus the frame's captured_unix_s (when the camera made
the frame available). Targets (issue 5): p50 <= 15 ms, p99 <= 40 ms, loop rate = camera rate.

url=None runs the service in-process: twin + LiveLoop + Hub, served by a minimal websockets
server over the Hub (what the /ws/live route does); url="ws://host:port/ws/live?token=..."
connects the clients to a running `lumenforce serve` instead (its loop rate then comes from
the "health" messages). Each of `repeats` windows of `seconds` gives p50/p99; the report is
their median.
"""

from __future__ import annotations

import asyncio
import json
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

P50_TARGET_MS = 15.0
P99_TARGET_MS = 40.0
GIL_SWITCH_S = 0.0005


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
            while time.monotonic() < end:
                try:
                    raw = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                now = time.time()
                message = json.loads(raw)
                if message.get("type") == "frame" and message.get("captured_unix_s"):
                    latencies.append(1e3 * (now - message["captured_unix_s"]))
                elif message.get("type") == "health":
                    health[:] = [message]

    async def report(ready: asyncio.Event) -> None:
        await ready.wait()
        print("connected", flush=True)
        while time.monotonic() < end:
            await asyncio.sleep(0.5)
            chunk = " ".join(f"{v:.3f}" for v in latencies)
            latencies.clear()
            print(chunk, flush=True)
            if health:
                print(json.dumps(health[0].get("loop", {})), flush=True)

    ready, count = asyncio.Event(), [0]
    tasks = [asyncio.create_task(client(ready, count)) for _ in range(n)]
    reporter = asyncio.create_task(report(ready))
    done, _ = await asyncio.wait([*tasks, reporter], return_when=asyncio.FIRST_EXCEPTION)
    for task in done:
        if task.exception() is not None:
            print(f"error: {task.exception()}", flush=True)
            return
    await asyncio.gather(*tasks, reporter)


class _HubServer:
    """A minimal /ws/live over a Hub (what the service's websocket route does), in a thread
    with its own event loop; `url` once started."""

    def __init__(self, hub: Any) -> None:
        self.hub = hub
        self.url = ""
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopped: asyncio.Event | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()),
                                        name="bench-server", daemon=True)

    def start(self) -> None:
        self._thread.start()
        if not self._ready.wait(10.0):
            raise RuntimeError("the bench's websocket server did not start")

    def stop(self) -> None:
        if self._loop is not None and self._stopped is not None:
            self._loop.call_soon_threadsafe(self._stopped.set)
        self._thread.join(5.0)

    async def _main(self) -> None:
        from websockets.asyncio.server import ServerConnection, serve
        from websockets.exceptions import ConnectionClosed

        async def handler(connection: ServerConnection) -> None:
            async with self.hub.subscribe() as subscription:
                try:
                    while True:
                        for text in await subscription.next_text():
                            await connection.send(text)
                except ConnectionClosed:
                    return

        self._loop = asyncio.get_running_loop()
        self._stopped = asyncio.Event()
        async with serve(handler, "127.0.0.1", 0, max_size=None) as server:
            port = next(iter(server.sockets)).getsockname()[1]
            self.url = f"ws://127.0.0.1:{port}/ws/live"
            self._ready.set()
            await self._stopped.wait()


def _drive(robot: Any, stop: threading.Event, insertion_mm_s: float, rotation_deg_s: float,
           lo_mm: float = 80.0, hi_mm: float = 200.0) -> None:
    """Push the wire back and forth between lo_mm and hi_mm, turning it, until stop."""
    direction = 1.0
    while not stop.is_set():
        tel = robot.telemetry()
        if direction > 0 and (tel.insertion_mm >= hi_mm or tel.state == "limit"):
            direction = -1.0
        elif direction < 0 and tel.insertion_mm <= lo_mm:
            direction = 1.0
        robot.command_velocity(direction * insertion_mm_s, rotation_deg_s * direction)
        stop.wait(0.1)
    robot.stop()


def _p(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def run_service_bench(echo: Callable[[str], None] = print, seconds: float = 10.0,
                      clients: int = 20, url: str | None = None, *, repeats: int = 3,
                      warmup_s: float = 3.0, insertion_mm_s: float = 10.0,
                      rotation_deg_s: float = 30.0,
                      switch_interval_s: float | None = GIL_SWITCH_S) -> dict[str, Any]:
    """Run the benchmark; returns medians over `repeats` windows of latency p50/p99 (ms),
    loop and camera rates (frames/s), dropped frames and whether the targets are met.
    switch_interval_s: sys.setswitchinterval for the in-process service while it runs (None:
    the interpreter's, 5 ms by default)."""
    if repeats < 1 or seconds <= 0 or clients < 1:
        raise ValueError(f"repeats, seconds and clients must be positive, got {repeats}, "
                         f"{seconds}, {clients}")
    stack: list[Callable[[], None]] = []
    # the loop and the server share one interpreter (the twin's physics and rendering run in
    # its worker process): a short GIL switch interval lets the frame worker in sooner, and
    # single-threaded OpenCV stops the analysis oversubscribing the 2 cores
    interval, cv_threads = sys.getswitchinterval(), cv2.getNumThreads()
    if switch_interval_s is not None:
        sys.setswitchinterval(switch_interval_s)
    cv2.setNumThreads(1)

    def restore() -> None:
        sys.setswitchinterval(interval)
        cv2.setNumThreads(cv_threads)

    stack.append(restore)
    loop = None
    camera_fps = None
    try:
        if url is None:
            from ..service.config import load_rig_config
            from ..service.hub import Hub
            from ..service.loop import LiveLoop, analyzer_factory
            from ..service.twin import DigitalTwin

            echo("starting the digital twin (1080p, 30 FPS) ...")
            config = load_rig_config(None, environ={})
            twin = DigitalTwin(config, insertion_mm=80.0)
            hub = Hub()
            loop = LiveLoop(twin.camera, analyzer_factory(twin.trial_config(), twin.roadmap),
                            hub, None, twin.robot.telemetry, twin.ft_sensor, config=config,
                            frame_unix_s=twin.camera.captured_unix_s,
                            wall_mm=twin.wall_polylines_mm())
            server = _HubServer(hub)
            server.start()
            stack.append(server.stop)
            twin.start()
            stack.append(twin.close)
            loop.start()
            stack.append(loop.close)
            stop_drive = threading.Event()
            driver = threading.Thread(target=_drive, args=(twin.robot, stop_drive,
                                                           insertion_mm_s, rotation_deg_s),
                                      daemon=True)
            driver.start()
            stack.append(stop_drive.set)
            target = server.url
            camera_fps = twin.camera.fps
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
            frames0 = loop.frames if loop is not None else 0
            dropped0 = loop.dropped_frames if loop is not None else 0
            t0 = time.monotonic()
            time.sleep(seconds)
            elapsed = time.monotonic() - t0
            lat = swarm.take()
            if loop is not None:
                loop_fps = (loop.frames - frames0) / elapsed
                dropped = float(loop.dropped_frames - dropped0)
            else:
                stats = swarm.health or {}
                loop_fps = float(stats.get("loop_fps") or len(lat) / max(clients, 1) / elapsed)
                camera_fps = stats.get("camera_fps", camera_fps)
                dropped = float(stats.get("dropped_frames") or 0)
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
                   "repeats": repeats, "url": url, "switch_interval_s": sys.getswitchinterval()
                   if switch_interval_s is None else switch_interval_s})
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

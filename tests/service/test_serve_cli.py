"""`lumenforce serve` as a user starts it: the dashboard URLs are printed only once the port
answers, and the liveness check needs no token."""

import queue
import subprocess
import sys
import threading

import httpx

from lumenforce.service.process import ServeProcess

SMALL_TWIN = "[camera]\nfps = 15\n[simulation]\nmm_per_px = 0.4\n"


def test_the_printed_dashboard_url_answers_at_once(tmp_path):
    service = ServeProcess(tmp_path, SMALL_TWIN)  # its rig.toml: a free port, known tokens
    proc = subprocess.Popen([sys.executable, "-m", "lumenforce", "serve", "--config",
                             str(service.rig)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in proc.stderr],
                              daemon=True)
    reader.start()
    seen: list[str] = []
    try:
        while True:
            line = lines.get(timeout=120)
            seen.append(line)
            if line.startswith("dashboard (operator):"):
                break
            assert proc.poll() is None, "".join(seen)
        url = line.split(": ", 1)[1].strip()
        assert url == f"{service.base}/?token={service.tokens['operator']}"
        # no retry: the port must answer the moment the URL is shown
        live = httpx.get(f"{service.base}/api/health", timeout=10)
        assert live.status_code == 200 and live.json() == {"status": "ok"}
        page = httpx.get(url, timeout=10)
        assert page.status_code == 200 and "<html" in page.text.lower()
        detail = httpx.get(f"{service.base}/api/health", timeout=10,
                           headers={"Authorization": f"Bearer {service.tokens['viewer']}"})
        assert detail.status_code == 200 and {"devices", "loop", "recorder"} <= set(detail.json())
        assert "starting" in seen[0]
    finally:
        proc.terminate()
        proc.wait(30)
        reader.join(30)  # the pipe ends with the process
        proc.stderr.close()

"""`lumenforce serve` as a child process on a free port with known tokens: what the service
benchmark and the end-to-end tests (crash recovery, the browser) run against."""

from __future__ import annotations

import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROLES = ("viewer", "operator", "researcher")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class ServeProcess:
    """The service in a child process with root/rig.toml (port, data_dir root/data, the role
    tokens, then `sections`: more RIG.toml text) and its stderr in root/serve.log."""

    def __init__(self, root: Path, sections: str = "",
                 tokens: dict[str, str] | None = None) -> None:
        self.tokens = tokens or {role: secrets.token_urlsafe(18) for role in ROLES}
        self.port = free_port()
        self.rig = root / "rig.toml"
        self.rig.write_text(
            f'[server]\nport = {self.port}\ndata_dir = "{root / "data"}"\n[auth]\n'
            + "".join(f'{role}_token = "{token}"\n' for role, token in self.tokens.items())
            + sections)
        self.log = root / "serve.log"
        self.base = f"http://127.0.0.1:{self.port}"
        self.ws_url = f"ws://127.0.0.1:{self.port}/ws/live?token={self.tokens['viewer']}"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout_s: float = 120.0, min_frames: int = 0) -> None:
        """Start it and wait until /api/health answers with at least min_frames analysed."""
        with self.log.open("ab") as log:  # the child keeps its own descriptor
            self.proc = subprocess.Popen([sys.executable, "-m", "lumenforce", "serve",
                                          "--config", str(self.rig)],
                                         stdout=subprocess.DEVNULL, stderr=log)
        deadline = time.monotonic() + timeout_s
        with self.client("viewer") as client:
            while time.monotonic() < deadline:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"lumenforce serve exited with {self.proc.returncode}: "
                                       f"{self.log_text()}")
                try:
                    health = client.get("/api/health")
                    if health.status_code == 200 and health.json()["loop"]["frames"] >= min_frames:
                        return
                except httpx.TransportError:
                    pass
                time.sleep(0.3)
        self.kill()
        raise RuntimeError(f"lumenforce serve did not come up in {timeout_s:g} s: "
                           f"{self.log_text()}")

    def client(self, role: str) -> httpx.Client:
        """A REST client with the role's bearer token."""
        return httpx.Client(base_url=self.base, timeout=10.0,
                            headers={"Authorization": f"Bearer {self.tokens[role]}"})

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def kill(self) -> None:
        """SIGKILL (a crash): nothing is shut down cleanly."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10.0)

    def stop(self, timeout_s: float = 20.0) -> None:
        """SIGINT (a clean shutdown), then SIGKILL if it does not end in time."""
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()

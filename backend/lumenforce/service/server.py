"""`lumenforce serve`: the data folder locked, the port bound and the runtime started before
uvicorn runs (each failure one line naming its cause), then the dashboard announced once the
port answers."""

from __future__ import annotations

import errno
import socket
from collections.abc import Callable
from pathlib import Path

import uvicorn

from lumenforce.errors import LumenForceError
from lumenforce.service.auth import Role
from lumenforce.service.config import RigConfig

SEND_BUFFER_BYTES = 128 * 1024
"""Kernel send buffer of every connection (the listening socket's value is inherited): a
client that stops reading backs up within about a second of frames, so the service sees it
(a slow send) instead of the kernel holding 20 s of old forces for it (autotuned to 4 MB)."""
SHUTDOWN_S = 3  # a request still running at SIGTERM gets this long (s)
PING_S, PONG_TIMEOUT_S = 1.0, 2.0
"""Websocket keepalive: a ping every second; a client whose pong is 2 s late is closed. The
ping queues behind everything already sent, so a client that stops reading (whose buffers
hold old frames) is cut within ~3 s and reconnects to live data, however slow its stream."""


class ServeError(LumenForceError):
    """The service cannot start as configured (the message names the cause)."""


class AnnouncingServer(uvicorn.Server):
    """A uvicorn server that calls on_listening() once its sockets accept connections (the
    lifespan, which starts the devices, has run by then), never before."""

    def __init__(self, config: uvicorn.Config, on_listening: Callable[[], None]) -> None:
        super().__init__(config)
        self._on_listening = on_listening

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        await super().startup(sockets)
        if self.started and not self.should_exit:
            self._on_listening()


def bind_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket on host:port (ServeError naming them when it cannot be had)."""
    try:
        infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        raise ServeError(f"server.host {host!r}: cannot be resolved ({exc.strerror})") from None
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        sock.bind(address)
        sock.listen(128)
    except OSError as exc:
        sock.close()
        why = ("in use (another service? choose another with --port or [server] port)"
               if exc.errno == errno.EADDRINUSE else exc.strerror or str(exc))
        raise ServeError(f"cannot listen on {host}:{port}: {why}") from None
    sock.set_inheritable(True)
    return sock


def run_service(rig: RigConfig, echo: Callable[[str], None],
                config_path: Path | None = None) -> None:
    """Run the service on rig until it is stopped (SIGINT/SIGTERM), echoing where it runs
    and, once the port answers, the dashboard URLs with the role tokens."""
    from lumenforce.service.app import create_app
    from lumenforce.service.runtime import Runtime

    runtime = Runtime(rig)
    runtime.config_path = config_path  # where the dashboard's settings are written back
    runtime.lock_data_dir()  # a second service on this folder stops here, naming the first
    try:
        sock = bind_socket(rig.server.host, rig.server.port)
    except BaseException:
        runtime.close()
        raise
    try:
        devices = ", ".join(f"{name} {getattr(rig, name).driver}"
                            for name in ("camera", "robot", "ft_sensor"))
        echo(f"LumenForce on {devices}; data in {rig.server.data_dir}; starting...")
        runtime.start()
        application = create_app(runtime)

        def announce() -> None:
            echo(f"dashboard (operator): {runtime.dashboard_url(Role.operator)}")
            echo(f"viewer:     {runtime.dashboard_url(Role.viewer)}")
            echo(f"researcher: {runtime.dashboard_url(Role.researcher)}")

        config = uvicorn.Config(application, workers=1, log_level="warning",
                                timeout_graceful_shutdown=SHUTDOWN_S,
                                ws_ping_interval=PING_S, ws_ping_timeout=PONG_TIMEOUT_S,
                                # each message is encoded once for every client; compressing
                                # it per connection (deflate keeps a context per client) cost
                                # the event loop more than everything else it does
                                ws_per_message_deflate=False)
        AnnouncingServer(config, announce).run(sockets=[sock])
    finally:
        runtime.close()
        sock.close()

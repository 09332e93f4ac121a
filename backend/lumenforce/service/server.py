"""`lumenforce serve`: uvicorn around the app, announcing the dashboard once it listens."""

from __future__ import annotations

import socket
from collections.abc import Callable

import uvicorn

from lumenforce.service.auth import Role
from lumenforce.service.config import RigConfig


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


def run_service(rig: RigConfig, echo: Callable[[str], None]) -> None:
    """Run the service on rig until it is stopped (SIGINT/SIGTERM), echoing where it runs
    and, once the port answers, the dashboard URLs with the role tokens."""
    from lumenforce.service.app import create_app
    from lumenforce.service.runtime import Runtime

    runtime = Runtime(rig)
    application = create_app(runtime)
    devices = ", ".join(f"{name} {getattr(rig, name).driver}"
                        for name in ("camera", "robot", "ft_sensor"))
    echo(f"LumenForce on {devices}; data in {rig.server.data_dir}; starting...")

    def announce() -> None:
        echo(f"dashboard (operator): {runtime.dashboard_url(Role.operator)}")
        echo(f"viewer:     {runtime.dashboard_url(Role.viewer)}")
        echo(f"researcher: {runtime.dashboard_url(Role.researcher)}")

    config = uvicorn.Config(application, host=rig.server.host, port=rig.server.port,
                            workers=1, log_level="warning")
    AnnouncingServer(config, announce).run()

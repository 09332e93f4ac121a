"""A started service on the digital twin (small frames, tmp data_dir) for the API tests."""

import contextlib
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest
from starlette.exceptions import StarletteDeprecationWarning

with warnings.catch_warnings():
    # starlette >= 1.x asks for httpx2 and warns (an error under filterwarnings) with httpx
    warnings.simplefilter("ignore", StarletteDeprecationWarning)
    from fastapi.testclient import TestClient

from lumenforce.service.app import create_app
from lumenforce.service.auth import Role
from lumenforce.service.config import rig_config_from_dict
from lumenforce.service.runtime import Runtime

MAX_UPLOAD_BYTES = 20_000


def rig(data_dir: Path, **sections: dict) -> dict:
    """A RIG.toml dict: the twin at 0.4 mm/px (540 x 960 px), 15 FPS, tmp data_dir."""
    data = {"server": {"data_dir": str(data_dir), "max_upload_bytes": MAX_UPLOAD_BYTES},
            "camera": {"fps": 15}, "simulation": {"mm_per_px": 0.4},
            "live": {"jpeg_rate_hz": 2.0, "jpeg_width_px": 320}}
    for name, values in sections.items():
        data[name] = {**data.get(name, {}), **values}
    return data


def make_runtime(data_dir: Path, **sections: dict) -> Runtime:
    return Runtime(rig_config_from_dict(rig(data_dir, **sections), environ={}))


class Service:
    """A TestClient on a started app plus the role headers."""

    def __init__(self, client: TestClient, runtime: Runtime) -> None:
        self.client = client
        self.runtime = runtime

    def token(self, role: Role) -> str:
        return self.runtime.tokens.token(role)

    def auth(self, role: Role | None) -> dict[str, str]:
        return {} if role is None else {"Authorization": f"Bearer {self.token(role)}"}


def wait_monitoring(runtime: Runtime, timeout_s: float = 120.0) -> None:
    """Until analysed frames flow (before that the service refuses insertion)."""
    deadline = time.monotonic() + timeout_s
    while not runtime.health()["monitor"]["ok"]:
        assert time.monotonic() < deadline, f"no analysed frame in {timeout_s} s"
        time.sleep(0.05)  # polling with a deadline


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Service]:
    runtime = make_runtime(tmp_path_factory.mktemp("svc"))
    app = create_app(runtime, frontend_dir=None)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_monitoring(runtime)
        yield Service(client, runtime)


@contextlib.contextmanager
def served(runtime: Runtime) -> Iterator[str]:
    """The runtime's app on a real uvicorn server on a free port (a thread), monitoring: its
    base URL; stopped at exit."""
    import threading

    import uvicorn

    from lumenforce.service.process import free_port

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(runtime, frontend_dir=None),
                                           host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 120
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "the server did not start"
        time.sleep(0.02)  # polling with a deadline
    wait_monitoring(runtime)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(30)

"""Runtime life cycle: a trial left recording is marked interrupted at the next start (its
data kept), tokens survive restarts, the dashboard is served when frontend/ has one, the
threads end with the app."""

import threading
import time

from lumenforce.service.app import create_app
from lumenforce.service.auth import Role

from .conftest import TestClient, make_runtime


def test_interrupted_trial_is_marked_at_the_next_start(tmp_path):
    first = make_runtime(tmp_path)
    with TestClient(create_app(first, frontend_dir=None)) as client:
        h = {"Authorization": f"Bearer {first.tokens.token(Role.operator)}"}
        trial = client.post("/api/trials", json={"target": "LCCA", "guidewire": "g",
                                                 "operator": "o"}, headers=h).json()
        client.post(f"/api/trials/{trial['id']}/start", headers=h)
        deadline = time.monotonic() + 60.0
        while True:  # polling until an analysed frame of the trial is committed
            first.recorder.flush()
            if client.get(f"/api/trials/{trial['id']}", headers=h).json()["frames"] > 0:
                break
            assert time.monotonic() < deadline, "no frame recorded in 60 s"
            time.sleep(0.05)  # polling with a deadline
        token = first.tokens.token(Role.operator)
    # the app went away without stopping the trial (as after a crash)
    second = make_runtime(tmp_path)
    with TestClient(create_app(second, frontend_dir=None)) as client:
        assert second.tokens.token(Role.operator) == token  # kept in tokens.json
        h = {"Authorization": f"Bearer {token}"}
        got = client.get(f"/api/trials/{trial['id']}", headers=h).json()
        assert got["status"] == "interrupted" and got["frames"] > 0
        assert client.get("/api/health", headers=h).json()["interrupted_at_start"] == \
            [trial["id"]]
        # an interrupted trial is no longer recording: a new one can start
        new = client.post("/api/trials", json={"target": "LCCA", "guidewire": "g",
                                               "operator": "o"}, headers=h).json()
        assert client.post(f"/api/trials/{new['id']}/start", headers=h).status_code == 200


def test_threads_end_with_the_app(tmp_path):
    before = {t.name for t in threading.enumerate()}
    runtime = make_runtime(tmp_path)
    with TestClient(create_app(runtime, frontend_dir=None)):
        assert runtime.loop.running
    # the app's shutdown joins its threads: none of ours is left once it returns
    left = {t.name for t in threading.enumerate() if t.is_alive()} - before
    assert not {n for n in left if n.startswith(("lumenforce", "jog"))}, left


def test_dashboard_is_served_when_present(tmp_path):
    front = tmp_path / "frontend"
    front.mkdir()
    (front / "index.html").write_text("<!doctype html><title>LumenForce</title>")
    runtime = make_runtime(tmp_path / "data")
    with TestClient(create_app(runtime, frontend_dir=front)) as client:
        page = client.get("/")
        assert page.status_code == 200 and "LumenForce" in page.text
        assert client.get("/api/trials").status_code == 401  # the API still wins
    bare = make_runtime(tmp_path / "data2")
    with TestClient(create_app(bare, frontend_dir=tmp_path / "nowhere")) as client:
        assert client.get("/").status_code == 404


def test_a_real_robot_that_cannot_connect_is_refused_naming_the_port(tmp_path):
    import pytest

    from lumenforce.service.runtime import RuntimeSetupError

    runtime = make_runtime(tmp_path, robot={"driver": "dynamixel",
                                            "port": str(tmp_path / "no-such-tty")})
    with pytest.raises(RuntimeSetupError, match="no-such-tty"):
        runtime.start()
    runtime.close()

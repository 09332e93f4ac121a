"""Two rigs' services on one PostgreSQL record at the same time: each its own trial, marked
with its [server] rig_name, and the trial list and the report split by rig."""

from __future__ import annotations

import contextlib
import time
import warnings

from starlette.exceptions import StarletteDeprecationWarning

from lumenforce.service.app import create_app
from lumenforce.service.auth import Role
from lumenforce.service.storage import downgrade

from ..storage.conftest import postgres_url
from .conftest import make_runtime, wait_monitoring

with warnings.catch_warnings():
    warnings.simplefilter("ignore", StarletteDeprecationWarning)
    from fastapi.testclient import TestClient


def test_two_services_on_one_postgres_record_at_once(tmp_path):
    url = postgres_url()
    downgrade(url, "base")
    with contextlib.ExitStack() as stack:
        clients = {}
        runtimes = []
        for rig in ("rig-a", "rig-b"):
            runtime = make_runtime(tmp_path / rig, server={"database_url": url, "rig_name": rig},
                                   ft_sensor={"tare_on_start": False})
            client = stack.enter_context(TestClient(create_app(runtime, frontend_dir=None),
                                                    raise_server_exceptions=False))
            runtimes.append(runtime)
            clients[rig] = (client, *({"Authorization": f"Bearer {runtime.tokens.token(role)}"}
                                      for role in (Role.operator, Role.researcher)))
        for runtime in runtimes:  # both started: the first warms up while the second starts
            wait_monitoring(runtime)
        trials = {}
        for rig, (client, op, _) in clients.items():
            trial = client.post("/api/trials", json={"target": "RCCA" if rig == "rig-a" else "LSA",
                                                     "guidewire": "stiff-035", "operator": rig},
                                headers=op).json()
            assert trial["rig"] == rig
            started = client.post(f"/api/trials/{trial['id']}/start", headers=op)
            assert started.status_code == 200, started.text
            trials[rig] = trial["id"]
        # both record at once: each one's frames grow while the other's does too
        deadline = time.monotonic() + 60.0
        while True:
            frames = {rig: client.get(f"/api/trials/{trials[rig]}", headers=op).json()["frames"]
                      for rig, (client, op, _) in clients.items()}
            statuses = {rig: client.get(f"/api/trials/{trials[rig]}", headers=op).json()["status"]
                        for rig, (client, op, _) in clients.items()}
            assert set(statuses.values()) == {"recording"}, statuses
            if min(frames.values()) >= 5:
                break
            assert time.monotonic() < deadline, f"frames recorded: {frames}"
            time.sleep(0.1)  # polling with a deadline (the recorder commits every 0.5 s)
        client_a, op_a, res_a = clients["rig-a"]
        refused = client_a.post(f"/api/trials/{trials['rig-b']}/stop", headers=op_a)
        assert refused.status_code == 409 and "belongs to rig 'rig-b'" in refused.text
        for rig, (client, op, _) in clients.items():
            assert client.post(f"/api/trials/{trials[rig]}/stop", headers=op).status_code == 200
        listed = client_a.get("/api/trials", params={"rig": "rig-b"}, headers=op_a).json()
        assert [t["id"] for t in listed] == [trials["rig-b"]]
        assert {t["id"] for t in client_a.get("/api/trials", headers=op_a).json()} == set(
            trials.values())
        report = client_a.get("/api/reports/by-target", params={"rig": "rig-a"},
                              headers=res_a).json()
        assert [(r["target"], r["trial_ids"]) for r in report] == [("RCCA", [trials["rig-a"]])]
    downgrade(url, "base")

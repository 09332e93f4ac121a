"""[safety] stop_on through the API: PUT /api/config/safety sets it (optional: old requests
keep it), GET shows it, the jog controller uses it, persist writes it to RIG.toml."""

import tomllib
from pathlib import Path

from lumenforce.service.auth import Role

OP = Role.operator


def test_stop_on_is_set_at_runtime_and_optional(service):
    client, h = service.client, service.auth(OP)
    runtime = service.runtime
    # the loop hands the contacts' upper bounds to the jog controller
    assert runtime.loop.on_cf_interval == runtime.jog.on_cf
    assert client.get("/api/config/safety", headers=h).json() == {
        "cf_limit_N": 0.3, "stop_on_limit": True, "stop_on": "estimate"}
    try:
        put = client.put("/api/config/safety", json={"cf_limit_N": 0.3, "stop_on_limit": True,
                                                     "stop_on": "upper"}, headers=h)
        assert put.status_code == 200, put.text
        assert put.json()["stop_on"] == "upper" and runtime.jog.state().stop_on == "upper"
        # an old request without stop_on changes the rest and keeps it
        old = client.put("/api/config/safety", json={"cf_limit_N": 0.25, "stop_on_limit": True},
                         headers=h)
        assert old.json() == {"cf_limit_N": 0.25, "stop_on_limit": True, "stop_on": "upper"}
        state = runtime.jog.state()
        assert (state.cf_limit_N, state.stop_on) == (0.25, "upper")
        bad = client.put("/api/config/safety", json={"cf_limit_N": 0.3, "stop_on_limit": True,
                                                     "stop_on": "bound"}, headers=h)
        assert bad.status_code == 422 and "stop_on" in bad.text
        assert runtime.safety_info()["stop_on"] == "upper"  # a refused request changes nothing
    finally:
        client.put("/api/config/safety", json={"cf_limit_N": 0.3, "stop_on_limit": True,
                                               "stop_on": "estimate"}, headers=h)
    assert runtime.jog.state().stop_on == "estimate"


def test_persist_writes_stop_on_and_the_default_as_no_key(service):
    client, h = service.client, service.auth(OP)
    before = client.get("/api/config/safety", headers=h).json()
    try:
        client.put("/api/config/safety", json={**before, "stop_on": "upper"}, headers=h)
        saved = client.post("/api/config/persist", headers=h).json()
        assert "safety.stop_on" in saved["written"]
        assert tomllib.loads(Path(saved["path"]).read_text())["safety"]["stop_on"] == "upper"
        client.put("/api/config/safety", json={**before, "stop_on": "estimate"}, headers=h)
        saved = client.post("/api/config/persist", headers=h).json()
        assert "stop_on" not in tomllib.loads(Path(saved["path"]).read_text())["safety"]
    finally:
        client.put("/api/config/safety", json=before, headers=h)

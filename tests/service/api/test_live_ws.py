"""Websocket /ws/live on the twin: hello first, then frame, ft and robot messages whose
derived numbers agree with their components; health lists the simulated devices."""

import math
import time

import pytest

from lumenforce.service.auth import Role


def _collect(ws, wanted, timeout_s=20.0):
    seen: dict[str, dict] = {}
    t_end = time.monotonic() + timeout_s
    while not wanted <= set(seen) and time.monotonic() < t_end:
        message = ws.receive_json()
        seen.setdefault(message["type"], message)
    return seen


def test_live_messages(service):
    token = service.token(Role.viewer)
    with service.client.websocket_connect(f"/ws/live?token={token}") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["role"] == "viewer"
        assert hello["cf_limit_N"] == service.runtime.config.safety.cf_limit_N
        assert len(hello["wall_mm"]) >= 1 and len(hello["wall_mm"][0][0]) == 2
        assert service.runtime.hub.clients == 1
        seen = _collect(ws, {"frame", "ft", "robot"})
    assert {"frame", "ft", "robot"} <= set(seen), sorted(seen)
    ft = seen["ft"]
    assert ft["f_N"] == pytest.approx(math.sqrt(ft["fx_N"] ** 2 + ft["fy_N"] ** 2
                                                + ft["fz_N"] ** 2), abs=1e-5)
    frame = seen["frame"]
    assert isinstance(frame["frame"], int) and frame["latency_ms"] >= 0.0
    for contact in frame["contacts"]:
        assert contact["f_N"] == pytest.approx(math.hypot(contact["fx_N"], contact["fy_N"]),
                                               abs=1e-5)
    if frame["max_f_N"] is not None:  # the loop feeds the CF restraint of the jog controller
        assert service.runtime.jog.state().last_cf_N is not None
    if frame["contacts"]:
        assert frame["max_f_N"] == pytest.approx(max(c["f_N"] for c in frame["contacts"]),
                                                 abs=1e-5)
    robot = seen["robot"]
    for key in ("insertion_mm", "rotation_deg", "insertion_mm_s", "rotation_deg_s", "state",
                "jog_active", "estop", "insert_blocked"):
        assert key in robot
    t_end = time.monotonic() + 2.0
    while service.runtime.hub.clients and time.monotonic() < t_end:
        time.sleep(0.02)  # polling with a deadline
    assert service.runtime.hub.clients == 0  # the subscription ended with the socket


def test_token_in_header_works_too(service):
    headers = {"Authorization": f"Bearer {service.token(Role.researcher)}"}
    with service.client.websocket_connect("/ws/live", headers=headers) as ws:
        assert ws.receive_json()["role"] == "researcher"


def test_estop_shows_in_robot_messages(service):
    service.client.post("/api/robot/estop", headers=service.auth(Role.viewer))
    try:
        with service.client.websocket_connect(
                f"/ws/live?token={service.token(Role.viewer)}") as ws:
            t_end = time.monotonic() + 5.0
            estop = False
            while not estop and time.monotonic() < t_end:
                message = ws.receive_json()
                estop = message["type"] == "robot" and message["estop"]
        assert estop
    finally:
        service.client.post("/api/robot/reset", headers=service.auth(Role.operator))


def test_health(service):
    deadline = time.monotonic() + 30.0
    while True:  # polling with a deadline until the loop has analysed a frame
        health = service.client.get("/api/health", headers=service.auth(Role.viewer)).json()
        if health["loop"]["frames"] > 0 or time.monotonic() > deadline:
            break
        time.sleep(0.05)  # polling with a deadline
    kinds = {d["kind"] for d in health["devices"]}
    assert kinds == {"simulated"} and len(health["devices"]) == 3
    assert health["loop"]["running"] is True and health["loop"]["frames"] > 0
    assert "pending" in health["recorder"]
    assert health["status"] == "ok", health
    assert isinstance(health["alarms"], list)


def test_dashboard_url_carries_the_operator_token(service):
    url = service.runtime.dashboard_url()
    assert url.startswith("http://127.0.0.1:8000/?token=")
    assert url.endswith(service.token(Role.operator))


def test_a_page_of_another_origin_is_refused_and_this_one_taken(service):
    from starlette.websockets import WebSocketDisconnect

    token = service.token(Role.viewer)
    with pytest.raises(WebSocketDisconnect) as refused:
        with service.client.websocket_connect(f"/ws/live?token={token}",
                                              headers={"origin": "http://evil.example"}) as ws:
            ws.receive_json()
    assert refused.value.code == 1008 and "origin" in refused.value.reason
    with service.client.websocket_connect(f"/ws/live?token={token}",
                                          headers={"origin": "http://testserver"}) as ws:
        assert ws.receive_json()["type"] == "hello"


def test_every_message_says_when_its_data_was_captured(service):
    token = service.token(Role.viewer)
    with service.client.websocket_connect(f"/ws/live?token={token}") as ws:
        hello = ws.receive_json()
        assert abs(hello["server_unix_s"] - time.time()) < 5
        seen = _collect(ws, {"frame", "ft", "robot", "health"})
    for kind, message in seen.items():
        assert isinstance(message["captured_unix_s"], float), kind
        assert time.time() - message["captured_unix_s"] < 10, kind
    assert seen["frame"]["captured_unix_s"] <= time.time()


def test_the_stale_rule_drops_old_streamed_data_and_keeps_state():
    from lumenforce.service.routes.live import STALE_S, is_stale

    now = 1_000_000.0
    assert is_stale("frame", now - STALE_S - 0.01, now)
    assert is_stale("image", now - 5.0, now) and is_stale("ft", now - 5.0, now)
    assert not is_stale("frame", now - STALE_S + 0.01, now)
    assert not is_stale("robot", now - 60.0, now) and not is_stale("alarm", now - 60.0, now)


async def test_the_hub_stamps_what_it_publishes_and_keeps_a_given_stamp():
    from lumenforce.service.hub import Hub

    hub = Hub()
    old = time.time() - 30.0
    async with hub.subscribe(replay=False) as sub:
        hub.publish({"type": "frame", "captured_unix_s": old})
        hub.publish({"type": "robot"})
        envelopes = await sub.next_envelopes(1.0)
    by_type = {e.message["type"]: e for e in envelopes}
    assert by_type["frame"].captured_unix_s == old
    assert abs(by_type["robot"].captured_unix_s - time.time()) < 5.0
    assert '"captured_unix_s"' in by_type["robot"].text

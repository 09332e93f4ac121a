"""The robot routes on the twin: jog moves it, the deadman stops it, never before 0.3 s after
the last jog (its exact timing is tested on a fake clock in test_jog.py), the estop latches
until reset, the CF limit restrains. Waits poll with generous deadlines: a loaded machine may
be slow, never wrong."""

import time

import pytest

from lumenforce.service.auth import Role

OP = Role.operator


def _state(service):
    return service.client.get("/api/robot", headers=service.auth(OP)).json()


def _wait(service, predicate, timeout_s):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        state = _state(service)
        if predicate(state):
            return state
        time.sleep(0.01)  # polling with a deadline
    raise AssertionError(f"not reached in {timeout_s} s: {_state(service)}")


@pytest.fixture(autouse=True)
def _idle(service):
    service.runtime.jog.reset()
    service.runtime.jog.stop()
    _wait(service, lambda s: s["insertion_mm_s"] == 0.0 and s["rotation_deg_s"] == 0.0, 2.0)
    yield
    service.runtime.jog.reset()
    service.runtime.jog.stop()


def test_jog_then_deadman_stops_the_robot(service):
    accel = service.runtime.robot.limits.insertion_accel_mm_s2
    start = _state(service)["insertion_mm"]
    t0 = time.monotonic()
    response = service.client.post("/api/robot/jog", json={"insertion_mm_s": 8.0,
                                                           "rotation_deg_s": 0.0},
                                   headers=service.auth(OP))
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["accepted_insertion_mm_s"] == 8.0 and body["deadman_s"] == 0.3
    assert body["jog_active"] is True and body["reason"] is None
    _wait(service, lambda s: s["insertion_mm_s"] > 0.0, 10.0)
    lapsed = _wait(service, lambda s: not s["jog_active"], 10.0)
    assert time.monotonic() - t0 >= 0.3  # never early
    assert service.runtime.jog.lapses >= 1
    # from <= 8 mm/s the ramp at accel mm/s^2 takes <= 8/accel s (plus the machine's delays)
    stopped = _wait(service, lambda s: s["insertion_mm_s"] == 0.0, 8.0 / accel + 10.0)
    assert stopped["insertion_mm"] > start  # it did move
    assert lapsed["state"] in ("moving", "stopped", "idle", "limit")


def test_renewed_jog_keeps_going_and_stop_ends_it(service):
    deadline = time.monotonic() + 10.0
    while True:  # renew as the dashboard does until the robot runs at the jog's speeds
        response = service.client.post("/api/robot/jog", json={"insertion_mm_s": 2.0,
                                                               "rotation_deg_s": 30.0},
                                       headers=service.auth(OP))
        assert response.status_code == 200 and response.json()["jog_active"]
        state = _state(service)
        if state["insertion_mm_s"] == pytest.approx(2.0) and \
                state["rotation_deg_s"] == pytest.approx(30.0):
            break
        assert time.monotonic() < deadline, state
        time.sleep(0.05)  # the dashboard's renewal cadence is 0.1 s
    stopped = service.client.post("/api/robot/stop", headers=service.auth(OP)).json()
    assert stopped["jog_active"] is False
    _wait(service, lambda s: s["insertion_mm_s"] == 0.0 and s["rotation_deg_s"] == 0.0, 10.0)


def test_estop_latches_until_reset(service):
    client, h = service.client, service.auth(OP)
    client.post("/api/robot/jog", json={"insertion_mm_s": 5.0}, headers=h)
    estop = client.post("/api/robot/estop", headers=service.auth(Role.viewer)).json()
    assert estop["estop"] is True and estop["jog_active"] is False
    assert estop["insertion_mm_s"] == 0.0  # no ramp: stopped at once
    refused = client.post("/api/robot/jog", json={"insertion_mm_s": -1.0}, headers=h)
    assert refused.status_code == 409 and "reset" in refused.json()["detail"]
    assert service.runtime.jog.check_deadman() is None  # no timer that could release it
    assert _state(service)["estop"] is True  # still latched
    assert client.post("/api/robot/reset", headers=service.auth(Role.viewer)).status_code == 403
    reset = client.post("/api/robot/reset", headers=h).json()
    assert reset["estop"] is False
    assert client.post("/api/robot/jog", json={"insertion_mm_s": 1.0},
                       headers=h).status_code == 200


def test_safety_change_reaches_the_jog_controller(service):
    """The restraint itself is tested in test_jog.py; here: the API sets the limit in use."""
    client, h = service.client, service.auth(OP)
    safety = client.put("/api/config/safety", json={"cf_limit_N": 0.25, "stop_on_limit": False},
                        headers=h)
    try:
        assert safety.json() == {"cf_limit_N": 0.25, "stop_on_limit": False, "stop_on": "estimate"}
        state = service.runtime.jog.state()
        assert (state.cf_limit_N, state.stop_on_limit) == (0.25, False)
        assert client.get("/api/config/safety", headers=h).json()["cf_limit_N"] == 0.25
    finally:
        client.put("/api/config/safety", json={"cf_limit_N": 0.3, "stop_on_limit": True},
                   headers=h)


def test_a_failing_device_stops_the_robot(service):
    client, h = service.client, service.auth(OP)
    assert client.post("/api/robot/jog", json={"insertion_mm_s": 3.0},
                       headers=h).json()["jog_active"]
    service.runtime.loop.on_device_error("camera", "camera: no frame for 2 s")  # as the loop
    state = _state(service)
    assert state["jog_active"] is False
    _wait(service, lambda s: s["insertion_mm_s"] == 0.0, 0.5)
    service.runtime.loop.on_device_error("camera", None)  # recovered: nothing to do

"""Through the service: a jog over REST reaches the (emulated) XH430 servos as goal
velocities in raw units and lapses to zero after the deadman time; the twin follows."""

import math
import time

import dynamixel_sdk.port_handler as sdk_port
import pytest
from fastapi.testclient import TestClient

from lumenforce.devices import dxl_units as units
from lumenforce.devices.dxl_emulator import DxlEmulator
from lumenforce.service.app import create_app
from lumenforce.service.auth import Role

from .api.conftest import make_runtime, wait_monitoring


@pytest.fixture(autouse=True)
def _short_latency(monkeypatch: pytest.MonkeyPatch) -> None:
    # a reply may take ~100 ms: the emulator is a thread of this process on a loaded machine
    monkeypatch.setattr(sdk_port, "LATENCY_TIMER", 50)


def _wait(condition, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.01)  # polling with a deadline
    return condition()


def test_a_rest_jog_reaches_the_servos_and_lapses(tmp_path):
    with DxlEmulator() as emulator:
        runtime = make_runtime(tmp_path, robot={"driver": "dynamixel", "port": emulator.port,
                                                "wheel_diameter_mm": 12.0})
        with TestClient(create_app(runtime)) as client:
            auth = {"Authorization": f"Bearer {runtime.tokens.token(Role.operator)}"}
            wait_monitoring(runtime)  # insertion is refused until the forces are watched
            response = client.post("/api/robot/jog", headers=auth,
                                   json={"insertion_mm_s": 6.0, "rotation_deg_s": -30.0})
            assert response.status_code == 200, response.text
            # raw = (mm/s) / (pi * D) * 60 / 0.229 rpm per unit, computed by hand here
            expected_insertion = round(6.0 / (math.pi * 12.0) * 60.0 / 0.229)
            expected_rotation = round(-30.0 / 360.0 * 60.0 / 0.229)
            assert expected_insertion == round(units.insertion_mm_s_to_raw(6.0, 12.0))
            assert _wait(lambda: emulator.servo(1).goal_velocity_raw == expected_insertion
                         and emulator.servo(2).goal_velocity_raw == expected_rotation, 1.0)
            jogged = time.monotonic()
            assert _wait(lambda: emulator.servo(1).goal_velocity_raw == 0
                         and emulator.servo(2).goal_velocity_raw == 0, 2.0)
            lapse_s = time.monotonic() - jogged
            assert lapse_s < 1.0  # the deadman (0.3 s) plus the bus and the watchdog thread
            state = client.get("/api/robot", headers=auth).json()
            assert state["jog_active"] is False
            assert state["insertion_mm"] > 0.0  # measured from the servo's position
            # the twin's wire follows the real robot's measured insertion
            assert _wait(lambda: abs(runtime._twin.pose()[0] - runtime.robot.telemetry()
                                     .insertion_mm) < 0.5, 3.0)

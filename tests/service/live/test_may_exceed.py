"""The cf_limit alarm's "may exceed" (amber) level: the loop, fed scripted analysis results on a
fake clock, raises it when only a contact's 90 % upper bound f_hi_N passes the limit, red when
an estimate f_N does, nothing for unknown (NaN) intervals; and the jog restraint with
[safety] stop_on = "upper" acts at the amber level, with "estimate" only at the red one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lumenforce.analysis.pipeline import FrameResult
from lumenforce.clock import FakeClock
from lumenforce.devices import RobotLimits, SimulatedRobot
from lumenforce.devices.protocols import Frame
from lumenforce.service import messages as msg
from lumenforce.service.config import RigConfigError, rig_config_from_dict
from lumenforce.service.jog import JogController, JogStateError, JogValueError
from lumenforce.service.loop import LiveLoop
from tests.service.live import test_loop

LIMIT = 0.3
LIMITS = RobotLimits(max_insertion_mm_s=20.0, max_rotation_deg_s=180.0,
                     insertion_accel_mm_s2=50.0, rotation_accel_deg_s2=720.0)


def _contact(contact_id: int, f_N: float, lo: float, hi: float) -> dict:
    return {"contact_id": contact_id, "s_mm": 20.0 * contact_id, "x_mm": 1.0, "y_mm": 2.0,
            "fx_N": f_N, "fy_N": 0.0, "f_N": f_N, "fn_N": f_N, "ft_N": 0.0, "f_lo_N": lo,
            "f_hi_N": hi, "point_px": (5, 6)}


def _result(*contacts: dict) -> FrameResult:
    return FrameResult(0, 0.0, "ok", length_mm=80.0, tip_mm=(1.0, 2.0), contacts=list(contacts),
                       max_f_N=max((c["f_N"] for c in contacts), default=0.0))


class _Plane:
    def points_to_mm(self, points):
        return 0.2 * np.asarray(points, float)


class ScriptedAnalyzer:
    """A FrameAnalyzer stand-in answering each frame with the result the test set next."""

    def __init__(self) -> None:
        self.plane = _Plane()
        self.boundary_mm = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
        self.next: FrameResult = _result()

    def analyze(self, image, index, t_s, rotation_deg):
        result = self.next
        result.index, result.t_s = index, t_s
        return result


class RecordingHub(test_loop.RecordingHub):
    def alarms(self) -> list[dict]:
        return [m for m in self.messages if m["type"] == "alarm" and m["kind"] == "cf_limit"]


class NoCamera:
    """The loop's frames come from the test (LiveLoop._process), never from a camera."""

    fps, size_px = 30.0, (8, 8)

    def captured_unix_s(self, frame):
        raise AssertionError("frame_unix_s is given")


class Rig:
    """A LiveLoop (analysis in the caller's thread, workers not started) whose CF goes to a
    JogController on the simulated robot, all on one fake clock."""

    def __init__(self, stop_on: str) -> None:
        self.clock = FakeClock()
        self.hub = RecordingHub()
        self.analyzer = ScriptedAnalyzer()
        self.robot = SimulatedRobot(LIMITS, insertion_mm=100.0)
        self.jog = JogController(self.robot, LIMITS, cf_limit_N=LIMIT, stop_on_limit=True,
                                 clock=self.clock, stop_on=stop_on)
        self.calls: list[tuple[float, bool]] = []
        self.loop = LiveLoop(NoCamera(), lambda: self.analyzer, self.hub, cf_limit_N=LIMIT,
                             on_cf=lambda f, over: self.calls.append((f, over)),
                             on_cf_interval=self.jog.on_cf,
                             frame_unix_s=lambda frame: self.clock.time(),
                             wall_mm=[np.array([[0.0, 0.0], [10.0, 0.0]])],
                             mm_per_px=(0.2, 0.2), clock=self.clock, analysis="thread")
        self.index = 0

    def frame(self, *contacts: dict) -> dict:
        """One analysed frame of these contacts; its frame message."""
        self.analyzer.next = _result(*contacts)
        self.loop._process(Frame(self.index, self.index / 30.0, np.zeros((8, 8), np.uint8)))
        self.index += 1
        self.clock.advance(1 / 30)
        frames = [m for m in self.hub.messages if m["type"] == "frame"]
        assert self.loop.errors == {}, self.loop.last_error
        return frames[-1]

    def close(self) -> None:
        self.loop.close()
        self.jog.close()


@pytest.fixture
def rig(request):
    r = Rig(getattr(request, "param", "estimate"))
    yield r
    r.close()


def test_amber_when_only_the_upper_bound_passes_red_when_the_estimate_does(rig):
    rig.frame(_contact(0, 0.1, 0.08, 0.2))  # well within: no alarm at all
    assert rig.hub.alarms() == []

    m = rig.frame(_contact(0, 0.1, 0.08, 0.2), _contact(1, 0.26, 0.2, 0.34))
    assert m["over_limit"] is False  # the estimate is within the limit
    (amber,) = rig.hub.alarms()
    assert amber["active"] and amber["level"] == "amber"
    assert amber["message"] == ("CF may exceed the 0.30 N limit: 0.26 N, up to 0.34 N (90 %) "
                                "at contact #1")
    assert amber["since_unix_s"] == pytest.approx(rig.clock.time() - 1 / 30)
    # the bound moving while amber: kept for GET /api/health, not pushed again
    rig.frame(_contact(1, 0.27, 0.2, 0.36))
    assert len(rig.hub.alarms()) == 1
    (state,) = rig.loop.alarms()
    assert state["level"] == "amber" and "up to 0.36 N" in state["message"]

    m = rig.frame(_contact(1, 0.31, 0.25, 0.4))  # the estimate passes: red
    assert m["over_limit"] is True
    red = rig.hub.alarms()[-1]
    assert red["active"] and red["level"] == "red" and "above the limit 0.3 N" in red["message"]
    assert red["since_unix_s"] == pytest.approx(rig.clock.time() - 1 / 30)  # red since now

    rig.frame(_contact(1, 0.25, 0.2, 0.33))  # back to amber
    assert rig.hub.alarms()[-1]["level"] == "amber"
    rig.frame(_contact(1, 0.2, 0.15, 0.3))  # the bound falls to the limit: cleared
    off = rig.hub.alarms()[-1]
    assert off["active"] is False and "level" not in off
    assert [(a["active"], a.get("level")) for a in rig.hub.alarms()] == [
        (True, "amber"), (True, "red"), (True, "amber"), (False, None)]
    assert rig.calls[-1] == (0.2, False) and rig.loop.alarms()[0]["active"] is False


def test_unknown_intervals_never_raise_the_amber_level(rig):
    rig.frame(_contact(0, 0.29, math.nan, math.nan), _contact(1, 0.1, 0.05, math.nan))
    assert rig.hub.alarms() == []
    rig.frame(_contact(0, 0.29, math.nan, math.nan), _contact(1, 0.1, 0.05, 0.31))
    assert rig.hub.alarms()[-1]["level"] == "amber"  # the one known bound does
    # an unknown interval with the estimate over the limit: red as always
    rig.frame(_contact(0, 0.35, math.nan, math.nan))
    assert rig.hub.alarms()[-1]["level"] == "red"


def test_alarm_levels_are_checked():
    assert "level" not in msg.alarm_message("cf_limit", False, "within", None)
    with pytest.raises(ValueError, match="level"):
        msg.alarm_message("cf_limit", True, "x", 1.0, level="orange")
    assert msg.may_exceed_text(0.0009, 0.0012, 0.001) == (
        "CF may exceed the 0.0010 N limit: 0.0009 N, up to 0.0012 N (90 %)")


@pytest.mark.parametrize("rig", ["upper"], indirect=True)
def test_stop_on_upper_refuses_insertion_at_the_amber_level(rig):
    rig.jog.jog(3.0, 10.0)  # inserting
    rig.frame(_contact(1, 0.26, 0.2, 0.34))  # amber: the running insertion stops
    assert rig.hub.alarms()[-1]["level"] == "amber"
    state = rig.jog.state()
    assert state.insert_blocked and state.stop_on == "upper" and state.last_cf_hi_N == 0.34
    assert state.command_insertion_mm_s == 0.0 and state.command_rotation_deg_s == 10.0
    with pytest.raises(JogStateError, match=r"may exceed the limit 0.3 N .*up to 0.340 N"):
        rig.jog.jog(1.0, 0.0)
    assert rig.jog.jog(-2.0, 5.0).insertion_mm_s == -2.0  # retraction (and rotation) accepted
    rig.frame(_contact(1, 0.26, math.nan, math.nan))  # an unknown bound: not blocked
    assert not rig.jog.state().insert_blocked
    rig.frame(_contact(1, 0.26, 0.2, 0.34))
    assert rig.jog.state().insert_blocked
    rig.frame(_contact(1, 0.2, 0.15, 0.29))  # the bound falls below the limit: released
    assert not rig.jog.state().insert_blocked
    assert rig.jog.jog(1.0, 0.0).insertion_mm_s == 1.0


def test_stop_on_estimate_lets_insertion_go_on_at_the_amber_level(rig):
    rig.jog.jog(3.0, 0.0)
    rig.frame(_contact(1, 0.26, 0.2, 0.34))
    assert rig.hub.alarms()[-1]["level"] == "amber"
    assert not rig.jog.state().insert_blocked
    assert rig.jog.jog(2.0, 0.0).insertion_mm_s == 2.0
    rig.frame(_contact(1, 0.31, 0.25, 0.4))  # the estimate passes: blocked as before
    assert rig.jog.state().insert_blocked
    with pytest.raises(JogStateError, match="0.310 N is over the limit"):
        rig.jog.jog(1.0, 0.0)
    assert rig.jog.jog(-1.0, 0.0).insertion_mm_s == -1.0


def test_changing_stop_on_applies_to_the_last_frame_at_once(rig):
    rig.frame(_contact(1, 0.26, 0.2, 0.34))
    assert not rig.jog.state().insert_blocked
    rig.jog.set_safety(LIMIT, True, "upper")
    assert rig.jog.state().insert_blocked
    rig.jog.set_safety(LIMIT, True)  # stop_on left as it is
    assert rig.jog.state().stop_on == "upper" and rig.jog.state().insert_blocked
    rig.jog.set_safety(LIMIT, True, "estimate")
    assert not rig.jog.state().insert_blocked
    with pytest.raises(JogValueError, match="stop_on"):
        rig.jog.set_safety(LIMIT, True, "lower")


def test_stop_on_is_a_validated_safety_setting():
    assert rig_config_from_dict({}, environ={}).safety.stop_on == "estimate"
    config = rig_config_from_dict({"safety": {"stop_on": "upper"}}, environ={})
    assert config.safety.stop_on == "upper"
    with pytest.raises(RigConfigError, match="safety.stop_on"):
        rig_config_from_dict({"safety": {"stop_on": "bound"}}, environ={})

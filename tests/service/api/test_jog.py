"""JogController on the simulated robot: limits, deadman expiry, latched estop, CF restraint."""

import math

import pytest

from lumenforce.clock import FakeClock
from lumenforce.devices import RobotLimits, SimulatedRobot
from lumenforce.service.jog import JogController, JogStateError, JogValueError

LIMITS = RobotLimits(max_insertion_mm_s=20.0, max_rotation_deg_s=180.0,
                     insertion_accel_mm_s2=50.0, rotation_accel_deg_s2=720.0)


@pytest.fixture
def robot() -> SimulatedRobot:
    return SimulatedRobot(LIMITS, insertion_mm=100.0)


@pytest.fixture
def jog(robot: SimulatedRobot):
    controller = JogController(robot, LIMITS, cf_limit_N=0.3, stop_on_limit=True)
    yield controller
    controller.close()


def test_jog_moves_and_reports(robot, jog):
    command = jog.jog(5.0, -30.0)
    assert (command.insertion_mm_s, command.rotation_deg_s) == (5.0, -30.0)
    # 5 mm/s at 50 mm/s^2 is reached after 0.1 s; advance 0.2 s: v = 5, x = 100 + 5*0.2 - 0.25
    telemetry = robot.advance(0.2)
    assert telemetry.insertion_mm_s == pytest.approx(5.0)
    assert telemetry.insertion_mm == pytest.approx(100.0 + 5.0 * 0.2 - 0.5 * 5.0 * 0.1)
    assert jog.state().jog_active


@pytest.mark.parametrize(("ins", "rot", "field", "limit"), [
    (20.5, 0.0, "insertion_mm_s", "20"), (-21.0, 0.0, "insertion_mm_s", "20"),
    (0.0, 181.0, "rotation_deg_s", "180"), (math.nan, 0.0, "insertion_mm_s", "finite"),
    (0.0, math.inf, "rotation_deg_s", "finite")])
def test_out_of_range_is_refused_naming_axis_and_limit(robot, jog, ins, rot, field, limit):
    with pytest.raises(JogValueError) as err:
        jog.jog(ins, rot)
    assert err.value.field == field and limit in str(err.value)
    assert robot.advance(0.5).insertion_mm_s == 0.0  # nothing was commanded


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock(monotonic_s=1000.0)


@pytest.fixture
def timed_jog(robot: SimulatedRobot, clock: FakeClock):
    controller = JogController(robot, LIMITS, cf_limit_N=0.3, stop_on_limit=True,
                               clock=clock)
    clock.wait_for_sleepers(1)  # the deadman thread parked: no jog, no deadline
    yield controller
    controller.close()


def test_deadman_lapses_300_ms_after_the_last_jog_never_before(robot, timed_jog, clock):
    timed_jog.jog(10.0, 0.0)
    clock.wait_for_sleepers(1)  # parked again, now until the deadline
    clock.advance(0.2999)
    assert timed_jog.check_deadman() == pytest.approx(0.0001)
    assert timed_jog.state().jog_active and timed_jog.lapses == 0
    assert clock.sleepers == 1  # the deadman thread is still waiting
    clock.advance(0.0001)  # 0.3 s: the deadman thread wakes and acts on its own
    clock.wait_for_sleepers(1)  # it has stopped the robot and parked again
    assert timed_jog.lapses == 1 and not timed_jog.state().jog_active
    # the robot was told to stop: from 10 mm/s at 50 mm/s^2 it is at rest 0.2 s later
    robot.advance(0.3)
    assert robot.advance(0.01).insertion_mm_s == 0.0
    clock.advance(10.0)  # no jog: nothing more to stop
    clock.wait_for_sleepers(1)
    assert timed_jog.lapses == 1


def test_renewed_jog_keeps_moving(robot, timed_jog, clock):
    for _ in range(8):
        timed_jog.jog(4.0, 0.0)
        clock.wait_for_sleepers(1)  # the deadman thread saw the renewal
        clock.advance(0.25)  # each renewal within the deadman
        assert timed_jog.check_deadman() == pytest.approx(0.05)
        assert timed_jog.state().jog_active
    assert timed_jog.lapses == 0
    assert robot.advance(0.2).insertion_mm_s == pytest.approx(4.0)
    clock.advance(0.05)  # not renewed: the last jog lapses 0.3 s after it
    clock.wait_for_sleepers(1)
    assert timed_jog.lapses == 1 and not timed_jog.state().jog_active


def test_a_stopped_jog_does_not_lapse(robot, timed_jog, clock):
    timed_jog.jog(6.0, 30.0)
    clock.wait_for_sleepers(1)
    timed_jog.stop()
    clock.advance(0.3)  # the deadman thread wakes at the old deadline and finds no jog
    clock.wait_for_sleepers(1)
    assert timed_jog.lapses == 0 and not timed_jog.state().jog_active


def test_zero_jog_is_no_live_jog(jog):
    jog.jog(0.0, 0.0)
    assert not jog.state().jog_active


def test_estop_latches_until_reset(robot, jog):
    jog.jog(10.0, 90.0)
    robot.advance(0.5)
    jog.estop()
    telemetry = robot.advance(0.01)
    assert telemetry.state == "fault" and telemetry.insertion_mm_s == 0.0
    assert jog.state().estop and not jog.state().jog_active
    with pytest.raises(JogStateError, match="emergency stop"):
        jog.jog(-1.0, 0.0)
    jog.reset()
    assert not jog.state().estop
    jog.jog(-1.0, 0.0)
    assert robot.advance(0.1).insertion_mm_s == pytest.approx(-1.0)


def test_cf_over_limit_blocks_insertion_only(robot, jog):
    jog.jog(5.0, 20.0)
    robot.advance(0.2)
    jog.on_cf(0.35, True)  # over the 0.3 N limit: the running insertion stops, rotation goes on
    telemetry = robot.advance(0.5)
    assert telemetry.insertion_mm_s == 0.0
    assert telemetry.rotation_deg_s == pytest.approx(20.0)
    state = jog.state()
    assert state.insert_blocked and "0.350 N" in state.message and "0.3 N" in state.message
    with pytest.raises(JogStateError, match="retraction"):
        jog.jog(1.0, 0.0)
    jog.jog(-2.0, 0.0)  # retraction accepted
    jog.jog(0.0, 45.0)  # rotation accepted
    jog.on_cf(math.nan, False)  # no wire / no solution: the block holds
    assert jog.state().insert_blocked
    jog.on_cf(0.29, False)  # the force fell below the limit
    assert not jog.state().insert_blocked
    jog.jog(1.0, 0.0)


def test_without_stop_on_limit_insertion_goes_on(robot, jog):
    jog.set_safety(0.3, stop_on_limit=False)
    jog.on_cf(1.0, True)
    assert not jog.state().insert_blocked
    jog.jog(3.0, 0.0)
    jog.set_safety(0.5, stop_on_limit=True)  # 1.0 N is over the new limit: blocked now
    assert jog.state().insert_blocked
    with pytest.raises(JogValueError, match="cf_limit_N"):
        jog.set_safety(0.0, True)

"""DigitalTwin: wall-clock stepping, frames and F/T, simulator errors stop the robot, and the
worker process (crash restart, dies with its parent, shared memory unlinked)."""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from lumenforce.clock import FakeClock
from lumenforce.core.profiles import get_profile
from lumenforce.devices.protocols import Camera, DeviceError, ForceSensor, Robot
from lumenforce.devices.twin_devices import TwinWorkerError
from lumenforce.sim.distance_grid import wire_wall
from lumenforce.sim.navigation import GuidewireSimulator, SimulationError
from lumenforce.sim.twin import DigitalTwin
from lumenforce.sim.twin_engine import TwinSpec

SPEC = TwinSpec(mm_per_px=0.4)
SHM_DIR = Path("/dev/shm")


class DeadEndSimulator(GuidewireSimulator):
    """The real simulator with a closed end at LIMIT_MM (a picklable sim_factory)."""

    LIMIT_MM = 62.0

    def step(self, insertion_mm, rotation_deg):
        if insertion_mm > self.LIMIT_MM:
            raise SimulationError("dead end: the tip is against the closed end (test)")
        return super().step(insertion_mm, rotation_deg)


def _gone(pid: int) -> bool:
    """The process has exited (a zombie nobody reaped counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] in ("Z", "X")


def _wait(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)  # polling with a deadline
    return True


@pytest.fixture(scope="module")
def twin():
    t = DigitalTwin(SPEC, insertion_mm=60.0)
    t.start()
    yield t
    worker = t.status()["worker"]
    t.close()
    assert _gone(worker["pid"]) and not (SHM_DIR / worker["shm_name"]).exists()


def test_devices_implement_the_protocols(twin):
    assert isinstance(twin.robot, Robot)
    assert isinstance(twin.camera, Camera)
    assert isinstance(twin.ft_sensor, ForceSensor)
    assert twin.camera.size_px == (540, 960)
    # the base point: BASE_OFFSET_MM past the access point along the access, at 0.4 mm/px
    from lumenforce.sim.trial import BASE_OFFSET_MM
    p = twin.phantom
    expected = (np.asarray(p.access_point_mm) + BASE_OFFSET_MM * np.asarray(p.access_direction))
    np.testing.assert_allclose(twin.base_px(), expected / 0.4)
    roadmap = twin.roadmap()
    assert roadmap.shape == (540, 960) and roadmap.dtype == np.uint8
    walls = twin.wall_polylines_mm()
    assert len(walls) >= 2
    # the reported walls are the physics' (and the camera's): where it stops the twin's wire
    radius_mm = 0.5 * get_profile(SPEC.profile).case_fields()["diameter_mm"]
    assert np.abs(wire_wall(p, radius_mm).distance(np.vstack(walls))).max() < 1e-3
    worker = twin.status()["worker"]
    assert worker["mode"] == "process" and worker["alive"] and worker["pid"] != os.getpid()
    assert (SHM_DIR / worker["shm_name"]).exists()


def test_robot_motion_moves_the_wire_in_real_time(twin):
    before = twin.robot.telemetry()
    twin.robot.command_velocity(10.0, 0.0)
    # a second of the twin's own clock (however long the machine takes for it)
    assert _wait(lambda: twin.robot.telemetry().t_s - before.t_s >= 1.0, 60.0)
    twin.robot.stop()
    after = twin.robot.telemetry()
    moved, elapsed = after.insertion_mm - before.insertion_mm, after.t_s - before.t_s
    # 10 mm/s after a 0.2 s ramp at 50 mm/s^2: 10 * (elapsed - 0.1) mm, within a tick
    assert moved == pytest.approx(10.0 * (elapsed - 0.1), abs=1.0)
    # at rest, the simulated wire is where the robot put it
    assert _wait(lambda: twin.robot.telemetry().insertion_mm_s == 0.0 and abs(
        twin.pose()[0] - twin.robot.telemetry().insertion_mm) <= 0.01, 60.0)
    wire = twin.wire_mm()
    assert np.isfinite(wire).all() and wire.shape[1] == 2
    assert twin.camera.wait_frame(10.0)
    frame = twin.camera.grab()
    assert frame is not None and frame.image.shape == (540, 960)
    assert not frame.image.flags.writeable
    # the wire is drawn darker than the empty vessel at its tip
    tip_px = np.round(wire[-3] / 0.4).astype(int)
    window = (slice(tip_px[1] - 2, tip_px[1] + 3), slice(tip_px[0] - 2, tip_px[0] + 3))
    assert frame.image[window].mean() < twin.roadmap()[window].mean() - 10
    assert abs(twin.camera.captured_unix_s(frame) - time.time()) < 5.0  # the clocks agree
    samples = twin.ft_sensor.read()
    assert samples and all(np.isfinite(s.as_tuple()).all() for s in samples)
    assert twin.status()["tick_errors"] == 0


@pytest.mark.parametrize("in_process", [True, False], ids=["thread", "process"])
def test_a_simulator_error_stops_the_robot_and_refuses_that_direction(in_process):
    twin = DigitalTwin(SPEC, insertion_mm=60.0, in_process=in_process,
                       sim_factory=DeadEndSimulator)
    twin.start()
    worker = twin.status()["worker"]
    try:
        twin.robot.command_velocity(10.0, 0.0)
        assert _wait(lambda: twin.block() is not None, 30.0)
        assert _wait(lambda: twin.robot.telemetry().state == "limit", 30.0)
        tel = twin.robot.telemetry()
        assert tel.insertion_mm_s == 0.0 and tel.state == "limit"
        assert "dead end" in tel.message
        assert twin.pose()[0] <= DeadEndSimulator.LIMIT_MM
        assert np.isfinite(twin.wire_mm()).all() and np.isfinite(twin.resultant()).all()
        refused = twin.robot.command_velocity(5.0, 0.0)
        assert refused.insertion_mm_s == 0.0 and "dead end" in (refused.reason or "")
        back = twin.robot.command_velocity(-5.0, 0.0)  # retraction is allowed
        assert back.insertion_mm_s == -5.0
        assert _wait(lambda: twin.block() is None, 30.0)  # backing off clears it
        twin.robot.stop()
        assert twin.running and twin.status()["tick_errors"] == 0
    finally:
        twin.close()
    assert not twin.running
    if not in_process:  # close() joined the worker and unlinked its memory
        assert _gone(worker["pid"]) and not (SHM_DIR / worker["shm_name"]).exists()


def test_a_crashed_worker_is_reported_and_restarted(twin):
    old = twin.status()["worker"]
    os.kill(old["pid"], 9)
    assert _wait(lambda: not twin.camera.status().ok, 30.0)
    assert "died" in twin.camera.status().message
    with pytest.raises(DeviceError, match="died"):
        twin.camera.grab()
    tel = twin.robot.telemetry()
    assert tel.state == "fault" and "digital twin failed" in tel.message
    assert _wait(lambda: twin.status()["worker"]["restarts"] == 1, 60.0)
    new = twin.status()
    assert new["worker"]["alive"] and new["worker"]["pid"] != old["pid"]
    assert "killed by signal 9" in new["last_error"] and new["worker"]["failures"] == 1
    assert _gone(old["pid"]) and not (SHM_DIR / old["shm_name"]).exists()
    assert twin.camera.status().ok
    # the wire restarts where it was and the operator can drive again after a reset
    assert twin.pose()[0] == pytest.approx(tel.insertion_mm, abs=0.01)
    twin.robot.reset()
    start = twin.robot.telemetry().insertion_mm
    twin.robot.command_velocity(-10.0, 0.0)
    assert _wait(lambda: twin.robot.telemetry().insertion_mm < start - 3.0, 60.0)
    twin.robot.stop()
    assert _wait(lambda: twin.robot.telemetry().insertion_mm_s == 0.0 and abs(
        twin.pose()[0] - twin.robot.telemetry().insertion_mm) < 0.01, 60.0)
    assert twin.pose()[0] < start - 2.0
    assert twin.camera.wait_frame(10.0) and twin.camera.grab() is not None
    assert twin.running


def test_a_failed_start_is_reported_clearly():
    before = set(SHM_DIR.glob(f"lumenforce_twin_{os.getpid()}_*"))
    with pytest.raises(TwinWorkerError, match="could not start: SimulationError: dead end"):
        DigitalTwin(SPEC, insertion_mm=70.0, sim_factory=DeadEndSimulator)
    assert set(SHM_DIR.glob(f"lumenforce_twin_{os.getpid()}_*")) == before  # unlinked


def test_the_worker_dies_with_its_parent(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent("""
        import os, signal
        from lumenforce.sim.twin import DigitalTwin
        from lumenforce.sim.twin_engine import TwinSpec
        if __name__ == "__main__":
            twin = DigitalTwin(TwinSpec(mm_per_px=0.8))
            twin.start()
            worker = twin.status()["worker"]
            print(worker["pid"], worker["shm_name"], flush=True)
            os.kill(os.getpid(), signal.SIGKILL)  # a crash: no close(), no atexit
    """))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == -9, proc.stderr
    pid, shm_name = proc.stdout.split()
    assert _wait(lambda: _gone(int(pid)), 10.0)
    assert _wait(lambda: not (SHM_DIR / shm_name).exists(), 10.0)  # the resource tracker's


def test_on_a_fake_clock_the_twin_runs_frame_by_frame():
    """Every device of the twin on one injected clock: each advance of one frame period makes
    exactly one frame, the F/T samples of that time and the robot's motion of that time."""
    clock = FakeClock()
    spec = TwinSpec(mm_per_px=0.8, fps=10.0, ft_rate_hz=20.0)
    twin = DigitalTwin(spec, insertion_mm=20.0, in_process=True, clock=clock)
    twin.start()
    try:
        clock.wait_for_sleepers(1)  # the twin thread waits for the first frame time
        assert not twin.camera.wait_frame(0.0) and twin.camera.grab() is None
        twin.robot.command_velocity(5.0, 0.0)
        for k in range(1, 21):  # 2 s of twin time, a frame period at a time
            clock.advance(0.1)
            clock.wait_for_sleepers(1)  # it ticked and waits for the next frame
            assert twin.camera.wait_frame(0.0)
            frame = twin.camera.grab()
            assert frame is not None and frame.index == k - 1
            assert frame.t_s == pytest.approx(0.1 * k)
            assert twin.camera.captured_unix_s(frame) == pytest.approx(clock.time())
            assert twin.camera.grab() is None  # one frame per period, handed out once
        assert twin.now_s() == pytest.approx(2.0)
        samples = twin.ft_sensor.read()
        assert [round(s.t_s, 6) for s in samples] == [round(0.05 * k, 6) for k in range(1, 41)]
        # 5 mm/s after a 0.1 s ramp at 50 mm/s^2: 5 * 2.0 - 0.25 mm, and the wire is there
        tel = twin.robot.telemetry()
        assert tel.t_s == pytest.approx(2.0)
        assert tel.insertion_mm == pytest.approx(20.0 + 9.75, abs=1e-6)
        assert twin.pose()[0] == pytest.approx(tel.insertion_mm, abs=1e-6)
        assert twin.status()["tick_errors"] == 0 and twin.status()["ticks"] == 20
    finally:
        twin.close()

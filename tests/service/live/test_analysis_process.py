"""The live analysis in a process of its own: the same numbers as in the loop's thread, a bad
request answered without losing the process, a killed process named and replaced; and on the
running service, a frozen analysis process caught by the monitoring watchdog."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from lumenforce.analysis.config import BaseConfig, CalibrationConfig, GuidewireConfig, TrialConfig
from lumenforce.service.config import RigConfig
from lumenforce.service.live_analysis import (
    AnalysisProcessError,
    ProcessAnalysis,
    ThreadAnalysis,
    make_analysis,
)
from lumenforce.service.loop import analyzer_factory
from lumenforce.service.twin_rig import twin_spec
from lumenforce.sim.truth import TWIN_CONTACT_DISTANCE_PX
from lumenforce.sim.twin_engine import TwinEngine


@pytest.fixture(scope="module")
def scene():
    """A twin's roadmap, the analysis settings that fit it and four frames of the wire going
    in and turning (contacts, so forces and stresses are compared too)."""
    rig = RigConfig()
    spec = twin_spec(rig)
    engine = TwinEngine(spec, insertion_mm=150.0)
    roadmap = engine.roadmap()
    base = engine.base_px()
    config = TrialConfig(
        calibration=CalibrationConfig(mm_per_px=rig.simulation.mm_per_px),
        base=BaseConfig(point_px=[base[0], base[1]]),
        guidewire=GuidewireConfig(profile=rig.simulation.profile),
        segmentation=rig.segmentation.model_copy(
            update={"contact_distance_px": TWIN_CONTACT_DISTANCE_PX}))
    frames = []
    for k in range(4):
        engine.advance(150.0 + 3.0 * k, 20.0 * k)
        image = np.zeros(spec.size_px, np.uint8)
        engine.render(image)
        frames.append(image)
    return config, roadmap, frames


@pytest.fixture
def process():
    analysis = ProcessAnalysis(1.0)
    yield analysis
    analysis.close()


def _same(a, b) -> None:
    ra, rb = a.result, b.result
    assert ra.status == rb.status and ra.index == rb.index
    assert len(ra.contacts) == len(rb.contacts)
    for ca, cb in zip(ra.contacts, rb.contacts, strict=True):
        assert ca["contact_id"] == cb["contact_id"]
        for key in ("f_N", "fx_N", "fy_N", "s_mm", "x_mm", "y_mm"):
            assert ca[key] == pytest.approx(cb[key], rel=1e-7, abs=1e-9), key
    assert ra.max_stress_MPa == pytest.approx(rb.max_stress_MPa, rel=1e-7)
    np.testing.assert_allclose(ra.shape_mm, rb.shape_mm, rtol=0, atol=1e-7)
    np.testing.assert_allclose(ra.stress_MPa, rb.stress_MPa, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(a.centerline_mm, b.centerline_mm, rtol=0, atol=1e-7)


def test_the_process_gives_what_the_thread_gives(scene, process):
    config, roadmap, frames = scene
    thread = ThreadAnalysis(1.0)
    view_p = process.rebuild(analyzer_factory(config, roadmap))
    view_t = thread.rebuild(analyzer_factory(config, lambda: roadmap))  # a callable pickles too
    assert view_p.mm_per_px == view_t.mm_per_px and view_p.origin_mm == view_t.origin_mm
    # the same to rounding: another process's OpenCV/BLAS may sum in another order (~1e-10)
    np.testing.assert_allclose(view_p.boundary_mm, view_t.boundary_mm, rtol=0, atol=1e-7)
    forces = 0
    for k, image in enumerate(frames):  # warm starts carry over from frame to frame in both
        out_p = process.analyze(image, k, k / 30.0, 20.0 * k)
        out_t = thread.analyze(image, k, k / 30.0, 20.0 * k)
        assert out_p.result.segmentation is None  # it stays in the process
        _same(out_p, out_t)
        forces += len(out_p.result.contacts)
    assert forces > 0, "no contact in the scene: nothing compared"


def test_a_failing_request_is_named_and_the_process_goes_on(scene, process):
    config, roadmap, frames = scene
    with pytest.raises(AnalysisProcessError, match="no analyzer"):
        process.analyze(frames[0], 0, 0.0, None)
    pid = process.pid
    with pytest.raises(AnalysisProcessError, match="analyzer build"):
        process.rebuild(analyzer_factory(config, np.zeros((0, 0), np.uint8)))
    with pytest.raises(ValueError, match="uint8"):
        process.analyze(frames[0].astype(float), 0, 0.0, None)
    process.rebuild(analyzer_factory(config, roadmap))
    assert process.analyze(frames[1], 1, 1 / 30, None).result.status in ("ok", "suspect")
    assert process.pid == pid  # the same process all along


def test_a_killed_process_is_named_and_replaced_at_the_next_rebuild(scene, process):
    config, roadmap, frames = scene
    process.rebuild(analyzer_factory(config, roadmap))
    pid = process.pid
    os.kill(pid, signal.SIGKILL)
    with pytest.raises(AnalysisProcessError, match="killed by signal 9"):
        process.analyze(frames[0], 0, 0.0, None)
    process.rebuild(analyzer_factory(config, roadmap))
    assert process.pid != pid
    assert process.analyze(frames[0], 0, 0.0, None).result.status in ("ok", "suspect")


def test_the_mode_is_checked():
    with pytest.raises(ValueError, match="process"):
        make_analysis("gpu", 1.0)


def test_a_frozen_analysis_process_is_caught_by_the_watchdog(tmp_path):
    """SIGSTOP freezes the real worker (nothing patched): the robot stops and the alarm names
    the frame being analysed; SIGCONT and frames flow and the monitor clears."""
    from fastapi.testclient import TestClient

    from lumenforce.service.app import create_app

    from ..api.conftest import make_runtime, wait_monitoring

    # a 3 s monitoring timeout: on a loaded machine the process's first frames come late
    # enough for the default 0.5 s to refuse the jog below (the watchdog doing its job; its
    # timing has tests of its own); a frozen worker is caught all the same
    runtime = make_runtime(tmp_path, live={"analysis": "process"},
                           safety={"monitor_timeout_s": 3.0})
    with TestClient(create_app(runtime, frontend_dir=None)) as client:
        wait_monitoring(runtime)
        op = {"Authorization": f"Bearer {runtime.tokens.token('operator')}"}
        loop = client.get("/api/health", headers=op).json()["loop"]
        assert loop["analysis"] == "process"
        pid = loop["analysis_pid"]
        assert pid and pid != os.getpid()
        assert client.post("/api/robot/jog", json={"insertion_mm_s": 5.0},
                           headers=op).status_code == 200
        os.kill(pid, signal.SIGSTOP)
        try:
            # the frozen worker holds the frame being analysed (a slow frame just before it
            # may raise the alarm a moment earlier, while the loop waits for the camera)
            deadline = time.monotonic() + 30
            while True:
                health = client.get("/api/health", headers=op).json()
                if not health["monitor"]["ok"] and "analysing frame" in health["monitor"][
                        "stage"]:
                    break
                assert time.monotonic() < deadline, f"the frozen analysis was not noticed: " \
                    f"{health['monitor']}"
                time.sleep(0.02)  # polling with a deadline
            assert health["status"] == "degraded"
            assert client.get("/api/robot", headers=op).json()["jog_active"] is False
        finally:
            os.kill(pid, signal.SIGCONT)
        deadline = time.monotonic() + 30
        while not runtime.health()["monitor"]["ok"]:
            assert time.monotonic() < deadline, "the monitor did not recover"
            time.sleep(0.02)  # polling with a deadline
        assert client.get("/api/health", headers=op).json()["loop"]["analysis_pid"] == pid

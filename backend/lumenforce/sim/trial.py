"""`lumenforce simulate`: a scripted cannulation in the digital twin, recorded as a trial that
`lumenforce analyze` reads as it is, with the simulator's ground truth beside it."""

from __future__ import annotations

import json
import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..core.profiles import get_profile
from ..core.tracking import ContactTracker
from ..devices.sim_ft import SimulatedForceSensor
from ..errors import LumenForceError
from ..io.trial_files import (
    CONTACT_COLUMNS,
    RESULTANT_COLUMNS,
    ROBOT_COLUMNS,
    CsvLog,
    trial_toml,
)
from ..io.video_writer import VideoWriter
from .camera_view import PhantomCamera
from .navigation import GuidewireSimulator, NavigationSettings, WireState
from .phantom_library import get_phantom
from .scenarios import get_scenario, run_scenario
from .truth import TWIN_CONTACT_DISTANCE_PX, truth_contacts

# A recorded trial's route depends on the kernels' rounding (each script reaches its target
# either way, after other tries): the trials the tests and `bench twin` analyse were recorded,
# and are still simulated, on the numpy reference. On the compiled kernels the RCCA
# cannulation gives 385 frames past the base, 12 of them not ok (under the 98 % the tests ask).
RECORDED_KERNELS = "numpy"
BASE_OFFSET_MM = 6.0  # the analysis window starts this far beyond the access point


class TrialWriteError(LumenForceError):
    """The simulated trial cannot be written."""


class _EncoderThread:
    """A VideoWriter fed from its own thread: FFmpeg's encoders release the GIL, so a video's
    encoding runs beside the simulator's stepping (the same frames, in the same order; a
    frame is not changed after it is handed over: PhantomCamera.frame returns a new array).
    A write error comes back at the next write or at close."""

    def __init__(self, writer: VideoWriter, depth: int = 8) -> None:
        self._writer = writer
        self._frames: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"encode {writer.path.name}",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (frame := self._frames.get()) is not None:
            if self._error is None:  # after an error, only drain (the producer never blocks)
                try:
                    self._writer.write(frame)
                except BaseException as exc:  # noqa: BLE001 - handed to the producer
                    self._error = exc

    def write(self, frame: np.ndarray) -> None:
        if self._error is not None:
            raise self._error
        self._frames.put(frame)

    def close(self) -> None:
        """Encode what is queued, then flush and finish the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._frames.put(None)
        self._thread.join()
        try:
            self._writer.close()
        finally:
            if self._error is not None:
                raise self._error


def simulate_trial(phantom_name: str, scenario_name: str, out_dir: Path, *, fps: float = 30.0,
                   insertion_mm_s: float = 15.0, rotation_deg_s: float = 90.0,
                   mm_per_px: float = 0.2, mu: float = 0.05, profile: str = "stiff-035",
                   seed: int = 0, lossless: bool = False,
                   progress: Callable[[int, float, float], None] | None = None
                   ) -> dict[str, Any]:
    """Run the scenario, writing video.mp4 (H.264), roadmap.png, trial.toml, resultant.csv,
    robot.csv, truth_contacts.csv and truth_shapes.json into out_dir (lossless: also
    video_lossless.mkv, FFV1, the same frames exactly); returns a short summary.
    progress(frames written, trial time s, insertion mm) after every simulator step."""
    phantom = get_phantom(phantom_name)
    scenario = get_scenario(scenario_name)
    material = get_profile(profile).case_fields()
    sim = GuidewireSimulator(phantom, material, NavigationSettings(mu=mu, kernels=RECORDED_KERNELS))
    camera = PhantomCamera(phantom, mm_per_px=mm_per_px, wire_radius_mm=sim.radius_mm)
    rng = np.random.default_rng(seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    height, width = camera.shape
    access = np.asarray(phantom.access_point_mm, float)
    direction = np.asarray(phantom.access_direction, float)
    base_mm = access + BASE_OFFSET_MM * direction
    base_px = camera.mm_to_px(base_mm[None, :])[0]
    # the wire runs on proximally from the access point to the image edge (the sheath)
    edge_len = 2.0 * (width + height) * mm_per_px
    proximal = access[None, :] - direction[None, :] * np.linspace(edge_len, 0, 50)[:, None]
    if not cv2.imwrite(str(out_dir / "roadmap.png"), camera.roadmap(rng)):
        raise TrialWriteError(f"{out_dir / 'roadmap.png'}: cannot be written")
    (out_dir / "trial.toml").write_text(trial_toml(
        mm_per_px, (float(base_px[0]), float(base_px[1])), profile, roadmap="roadmap.png",
        telemetry="robot.csv", contact_distance_px=TWIN_CONTACT_DISTANCE_PX,
        ei_tolerance=0.0,  # the simulated wire is its profile: its EI is exact
        header="# written by lumenforce simulate: analyse with\n"
               "#   lumenforce analyze video.mp4 --config trial.toml --out analysis\n"))
    videos = [_EncoderThread(VideoWriter(out_dir / "video.mp4", fps, (height, width)))]
    if lossless:
        videos.append(_EncoderThread(VideoWriter(out_dir / "video_lossless.mkv", fps,
                                                 (height, width), lossless=True)))
    clock = {"t": 0.0, "next": 0.0, "frame": 0, "insertion": 0.0, "rotation": 0.0, "peak": 0.0}
    shapes: list[dict[str, Any]] = []
    tracker = ContactTracker()
    resultant = {"now": np.zeros(6)}
    sensor = SimulatedForceSensor(lambda t: tuple(resultant["now"]), seed=seed)
    with CsvLog(out_dir / "truth_contacts.csv", CONTACT_COLUMNS) as truth_log, \
            CsvLog(out_dir / "resultant.csv", RESULTANT_COLUMNS) as ft_log, \
            CsvLog(out_dir / "robot.csv", ROBOT_COLUMNS) as robot_log:
        robot_log.write(dict.fromkeys(ROBOT_COLUMNS, 0.0))

        def record(state: WireState) -> None:
            dt = (abs(state.insertion_mm - clock["insertion"]) / insertion_mm_s
                  + abs(state.rotation_deg - clock["rotation"]) / rotation_deg_s)
            speed = ((state.insertion_mm - clock["insertion"]) / dt if dt > 0 else 0.0,
                     (state.rotation_deg - clock["rotation"]) / dt if dt > 0 else 0.0)
            clock["insertion"], clock["rotation"] = state.insertion_mm, state.rotation_deg
            clock["t"] += dt
            robot_log.write(dict(zip(ROBOT_COLUMNS, (clock["t"], state.insertion_mm,
                                                     state.rotation_deg, *speed), strict=True)))
            fx, fy, tz = sim.resultant_on_phantom(state)
            resultant["now"] = np.array([fx, fy, 0.0, 0.0, 0.0, tz])
            sensor.advance_to(clock["t"])
            for sample in sensor.read():
                ft_log.write(dict(zip(RESULTANT_COLUMNS, (sample.t_s, *sample.as_tuple(),
                                                          *sensor.tare_offset), strict=True)))
            while clock["next"] <= clock["t"] + 1e-12:
                _write_frame(state, clock["next"])
                clock["next"] += 1.0 / fps
            if progress is not None:
                progress(int(clock["frame"]), clock["t"], state.insertion_mm)

        def _write_frame(state: WireState, t_s: float) -> None:
            shape = sim.shape_world(state)
            wire = np.vstack([proximal, shape[:, 1:3]])
            image = camera.frame(wire, rng)
            for video in videos:
                video.write(image)
            rows = truth_contacts(sim, state, s_offset_mm=BASE_OFFSET_MM)
            rows = [r for r in rows if r["s_mm"] > 0]
            ids = tracker.update(np.array([r["s_mm"] for r in rows]),
                                 np.array([[r["x_mm"], r["y_mm"]] for r in rows]).reshape(-1, 2))
            clock["peak"] = max([clock["peak"], *(r["f_N"] for r in rows)])
            for r, contact_id in zip(rows, ids, strict=True):
                truth_log.write({"frame": clock["frame"], "t_s": t_s, "contact_id": contact_id,
                                 **r})
            shapes.append({"frame": clock["frame"], "t_s": t_s,
                           "insertion_mm": state.insertion_mm, "rotation_deg": state.rotation_deg,
                           "shape": shape.round(5).tolist()})
            clock["frame"] += 1

        try:
            result = run_scenario(scenario, sim, on_step=record,
                                  insertion_step_mm=insertion_mm_s / fps,
                                  rotation_step_deg=rotation_deg_s / fps)
        finally:
            _close_all(videos)
    (out_dir / "truth_shapes.json").write_text(json.dumps(
        {"phantom": phantom_name, "scenario": scenario_name, "mm_per_px": mm_per_px,
         "base_offset_mm": BASE_OFFSET_MM, "frames": shapes}))
    return {"frames": clock["frame"], "duration_s": clock["t"], "reached": result.reached,
            "target": scenario.target_vessel, "message": result.message,
            "max_insertion_mm": max((s["insertion_mm"] for s in shapes), default=0.0),
            "peak_truth_cf_N": clock["peak"]}


def _close_all(videos: list[_EncoderThread]) -> None:
    """Close every video (each is finished even when another fails); the first error raised."""
    errors: list[BaseException] = []
    for video in videos:
        try:
            video.close()
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            errors.append(exc)
    if errors:
        raise errors[0]

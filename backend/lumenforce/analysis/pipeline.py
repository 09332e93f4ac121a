"""The per-frame capture -> segment -> solve step, shared by offline analysis and the live
service: segmentation of a frame against the roadmap's vessel boundary, calibration to mm,
model preparation, the inverse solve (warm-started from the previous frame) and contact
tracking. One FrameAnalyzer per trial: it keeps the previous frame's state."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from ..core.calibration import Calibration
from ..core.fem import solve_case
from ..core.fem.frame import result_to_world
from ..core.model_prep import (
    MeasuredContact,
    MeasuredWire,
    build_case,
    contact_deflections,
    contact_forces_world,
    shape_error,
)
from ..core.profiles import rotated_material
from ..core.segmentation import segment_frame, vessel_boundary
from ..core.segmentation.roadmap import clean_roadmap
from ..core.segmentation.types import FrameSegmentation, SegmentationParams
from ..core.tracking import ContactTracker
from ..errors import ConvergenceError


@dataclass
class FrameResult:
    """One analysed frame. contacts: dicts with contact_id, s_mm, x_mm, y_mm, fx_N, fy_N, f_N,
    fn_N, ft_N (image mm frame) and point_px; shape_mm: the FEM shape [s, x, y] (image mm
    frame) or None; status "ok", "no_wire" or "no_convergence" (message says why)."""

    index: int
    t_s: float
    status: str
    length_mm: float = math.nan
    tip_mm: tuple[float, float] = (math.nan, math.nan)
    contacts: list[dict[str, Any]] = field(default_factory=list)
    max_f_N: float = math.nan
    max_stress_MPa: float = math.nan
    shape_rmse_mm: float = math.nan
    shape_maxe_mm: float = math.nan
    deflection_mm: float = math.nan
    seconds: float = 0.0
    segmentation: FrameSegmentation | None = None
    shape_mm: np.ndarray | None = None
    message: str = ""


PLAUSIBLE_RMSE_MM = 2.0  # a model shape farther than this from the measured one is suspect
PULL_TOLERANCE_N = 2e-3  # a wall force more negative than this (the wall pulling) is no contact
MAX_DROPPED = 4


@dataclass
class _Fit:
    """One inverse solve: the result, per used contact its force (image frame), the used
    contacts' indices into the measured ones, the model shape [s, x, y] (image frame), the
    case, the shape errors against the measurement, and how many contacts were dropped."""

    solved: dict[str, Any]
    forces: list[dict[str, float]]
    used: list[int]
    world_shape: np.ndarray
    case: dict[str, Any]
    rmse_mm: float
    maxe_mm: float
    dropped: int


class FrameAnalyzer:
    """Analyses the frames of one trial in order (contact ids and warm starts carry over)."""

    def __init__(self, roadmap_gray: np.ndarray, calibration: Calibration, base_px: np.ndarray,
                 material: dict[str, Any], params: SegmentationParams, contact_kind: str = "wall"
                 ) -> None:
        self.calibration = calibration
        # frames are undistorted before they are measured: their pixels map to mm through the
        # plane homography alone (points_to_mm of the full model would undistort them twice)
        self.plane = (Calibration.from_homography(calibration.homography)
                      if calibration.camera_matrix is not None else calibration)
        self.params = params
        self.base_px = np.asarray(base_px, dtype=float)
        self.material = dict(material)
        self.kind = contact_kind
        roadmap = calibration.undistort_image(roadmap_gray)
        # a wire in the roadmap: its outline is no vessel wall (those edges are removed) and
        # the wire contrast of later frames is measured against the roadmap painted over
        self.roadmap = roadmap
        painted, self.roadmap_wire = clean_roadmap(roadmap, params)
        boundary = vessel_boundary(roadmap, params, wire_mask=(
            self.roadmap_wire if self.roadmap_wire.any() else None))
        if self.roadmap_wire.any():
            k = params.blur_ksize
            boundary = replace(boundary, roadmap_blurred=cv2.GaussianBlur(painted, (k, k), 0))
        self.boundary = boundary
        self.boundary_mm = self.plane.points_to_mm(self.boundary.points_px)
        self.tracker = ContactTracker()
        self._previous: dict[str, Any] | None = None

    @property
    def roadmap_has_wire(self) -> bool:
        """Whether the roadmap showed a wire: walls it touched there cannot be measured."""
        return bool(self.roadmap_wire.any())

    @property
    def frame_shape(self) -> tuple[int, int]:
        return self.roadmap.shape[:2]  # type: ignore[return-value]

    def measure(self, seg: FrameSegmentation) -> MeasuredWire:
        """The segmentation in the image's mm frame (arc lengths integrated in mm)."""
        centerline = self.plane.points_to_mm(seg.centerline.points_px)
        s_mm = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(centerline, axis=0).T))))
        contacts = []
        for c in seg.contacts:
            point = self.plane.points_to_mm(np.asarray(c.point_px, float)[None, :])[0]
            normal = self.plane.vectors_to_mm(np.asarray(c.point_px, float)[None, :],
                                              np.asarray(c.normal, float)[None, :])[0]
            contacts.append(MeasuredContact(float(s_mm[c.index]), point, normal))
        return MeasuredWire(centerline, s_mm, tuple(contacts))

    def _solve(self, measured: MeasuredWire, material: dict[str, Any]) -> _Fit:
        """The inverse solve on the physical branch: warm from the previous frame when that
        gives a plausible fit (no wall pulling on the wire, the model shape on the measured
        one), else from the geometric start; the better of the two otherwise."""
        starts = [self._previous, None] if self._previous is not None else [None]
        best: _Fit | None = None
        error: ConvergenceError | None = None
        for start in starts:
            try:
                fit = self._fit(measured, material, start)
            except ConvergenceError as exc:
                error = exc
                continue
            if not fit.dropped and fit.rmse_mm <= PLAUSIBLE_RMSE_MM:
                return fit
            if best is None or (fit.dropped, fit.rmse_mm) < (best.dropped, best.rmse_mm):
                best = fit
        if best is None:
            assert error is not None
            raise error
        return best

    def _fit(self, measured: MeasuredWire, material: dict[str, Any],
             start: dict[str, Any] | None) -> _Fit:
        """Solve with the measured contacts; a wall cannot pull, so while some contact's
        normal force is below -PULL_TOLERANCE_N the most negative one is dropped (it was not
        touching: a corner or a wire only grazing the wall) and the rest re-solved."""
        keep = list(range(len(measured.contacts)))
        dropped = 0
        while True:
            subset = replace(measured, contacts=tuple(measured.contacts[i] for i in keep))
            case, frame, used_subset = build_case(subset, material, self.kind, start)
            solved = solve_case(case)
            solved.pop("initial", None)
            forces = contact_forces_world(solved, frame, subset, used_subset, self.kind)
            used = [keep[i] for i in used_subset]
            pulling = [k for k, f in enumerate(forces) if f["fn_N"] < -PULL_TOLERANCE_N]
            if self.kind != "wall" or not pulling or dropped >= MAX_DROPPED:
                world = np.asarray(result_to_world(solved, frame)["shape"])
                rmse, maxe = shape_error(measured, world)
                return _Fit(solved, forces, used, world, case, rmse, maxe,
                            dropped + len(pulling))
            worst = min(pulling, key=lambda k: forces[k]["fn_N"])
            keep.remove(used[worst])
            dropped += 1
            start = solved

    def analyze(self, frame_gray: np.ndarray, index: int, t_s: float,
                rotation_deg: float | None = None) -> FrameResult:
        """Segment and solve one frame; rotation_deg: the robot's measured rotation of the wire
        then (turns the angled tip's rest curvature), None: the tip as in its profile."""
        t0 = time.perf_counter()
        image = self.calibration.undistort_image(frame_gray)
        seg = segment_frame(image, self.boundary, self.base_px, self.params)
        result = FrameResult(index, t_s, seg.status, segmentation=seg)
        if seg.status != "ok" or len(seg.centerline.points_px) < 4:
            result.status = "no_wire" if seg.status == "ok" else seg.status
            self._previous = None
            self.tracker.update(np.zeros(0), np.zeros((0, 2)))
            result.seconds = time.perf_counter() - t0
            return result
        measured = self.measure(seg)
        result.length_mm = measured.length_mm
        result.tip_mm = (float(measured.centerline_mm[-1, 0]),
                         float(measured.centerline_mm[-1, 1]))
        material = (self.material if rotation_deg is None
                    else rotated_material(self.material, rotation_deg))
        try:
            fit = self._solve(measured, material)
        except ConvergenceError as exc:
            result.status, result.message = "no_convergence", str(exc)
            self._previous = None
            self.tracker.update(np.zeros(0), np.zeros((0, 2)))
            result.seconds = time.perf_counter() - t0
            return result
        solved, forces, used, world = fit.solved, fit.forces, fit.used, fit.world_shape
        self._previous = solved
        walls = np.array([self.plane.points_to_mm(
            np.asarray(seg.contacts[i].wall_px, float)[None, :])[0] for i in used]).reshape(-1, 2)
        ids = self.tracker.update(np.array([f["s_mm"] for f in forces]), walls)
        contacts: list[dict[str, Any]] = []
        for force, contact_id, i in zip(forces, ids, used, strict=True):
            contacts.append({**force, "contact_id": contact_id,
                             "point_px": np.asarray(seg.contacts[i].point_px, float)})
        result.contacts = contacts
        result.shape_mm = world[:, :3]
        result.max_f_N = max((f["f_N"] for f in contacts), default=0.0)
        result.max_stress_MPa = float(solved["max_stress_MPa"])
        result.shape_rmse_mm, result.shape_maxe_mm = fit.rmse_mm, fit.maxe_mm
        deflections = contact_deflections(fit.case)
        result.deflection_mm = float(deflections.mean()) if len(deflections) else math.nan
        result.seconds = time.perf_counter() - t0
        return result

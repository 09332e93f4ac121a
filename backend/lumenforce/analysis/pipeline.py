"""The per-frame capture -> segment -> solve step, shared by offline analysis and the live
service: segmentation of a frame against the roadmap's vessel boundary, calibration to mm,
model preparation, the inverse solve (warm-started from the previous frame) and contact
tracking. One FrameAnalyzer per trial: it keeps the previous frame's state."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from lumenforce.io.trial_files import CONTACT_COLUMNS, SUSPECT, WITH_FORCES

from ..core.calibration import Calibration
from ..core.fem.solve import BeamResult
from ..core.inverse import InverseFit, solve_frame
from ..core.model_prep import MeasuredContact, MeasuredWire, contact_deflections
from ..core.profiles import rotated_material
from ..core.segmentation import segment_frame, vessel_boundary
from ..core.segmentation.roadmap import clean_roadmap
from ..core.segmentation.types import FrameSegmentation, SegmentationParams
from ..core.segmentation.vessel import edge_polylines_px
from ..core.tracking import ContactTracker
from ..core.uncertainty import force_intervals, frame_errors
from ..errors import ConvergenceError
from .config import CalibrationConfig, GuidewireConfig, ModelConfig, SegmentationConfig


@dataclass
class FrameResult:
    """One analysed frame. contacts: dicts with contact_id, s_mm, x_mm, y_mm, fx_N, fy_N, f_N,
    fn_N, ft_N (image mm frame), f_lo_N, f_hi_N (the 90 % interval of f_N; NaN: unknown) and
    point_px; position_sigma_mm: the 1-sigma wire position error the intervals assume;
    shape_mm: the FEM shape [s, x, y] (image mm frame) or None; stress_MPa: the bending
    stress along it, (m, 2) rows [s_mm, MPa] per FEM node from the solver's end moments
    (max_stress_MPa is its maximum), or None; status "ok",
    "suspect" (forces given, but the model misses the measured wire by more than
    SHAPE_TOLERANCE_MM), "no_wire" or "no_convergence" (message says why)."""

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
    stress_MPa: np.ndarray | None = None
    position_sigma_mm: float = math.nan
    interval_seconds: float = 0.0  # of `seconds`, what the force intervals took


    def frame_row(self) -> dict[str, Any]:
        """Its frames.csv row (FRAME_COLUMNS; NaN where a figure is unknown)."""
        return {"frame": self.index, "t_s": self.t_s, "status": self.status,
                "length_mm": self.length_mm, "tip_x_mm": self.tip_mm[0],
                "tip_y_mm": self.tip_mm[1],
                "n_contacts": len(self.contacts) if self.status in WITH_FORCES else None,
                "max_f_N": self.max_f_N, "max_stress_MPa": self.max_stress_MPa,
                "shape_rmse_mm": self.shape_rmse_mm, "shape_maxe_mm": self.shape_maxe_mm,
                "seconds": self.seconds}

    def contact_rows(self) -> list[dict[str, Any]]:
        """Its contacts.csv rows (CONTACT_COLUMNS)."""
        return [{"frame": self.index, "t_s": self.t_s,
                 **{k: c[k] for k in CONTACT_COLUMNS[2:]}} for c in self.contacts]


SHAPE_TOLERANCE_MM = 2.0  # a model farther than this anywhere from the measured wire is suspect


class FrameAnalyzer:
    """Analyses the frames of one trial in order (contact ids and warm starts carry over)."""

    def __init__(self, roadmap_gray: np.ndarray, calibration: Calibration, base_px: np.ndarray,
                 material: dict[str, Any], params: SegmentationParams, contact_kind: str = "wall",
                 ei_tolerance: float = 0.15) -> None:
        self.calibration = calibration
        self.ei_tolerance = float(ei_tolerance)  # EI's 90 % relative range, for the intervals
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
        self._previous: BeamResult | None = None

    @property
    def roadmap_has_wire(self) -> bool:
        """Whether the roadmap showed a wire: walls it touched there cannot be measured."""
        return bool(self.roadmap_wire.any())

    def wall_polylines_mm(self) -> list[np.ndarray]:
        """The roadmap's vessel walls as polylines (each (n, 2) mm, image frame): what the
        dashboard draws and the wall CF map bins when no phantom model gives the walls."""
        return [self.plane.points_to_mm(p) for p in edge_polylines_px(self.boundary.edges)]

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
            contacts.append(MeasuredContact(float(s_mm[c.index]), point, normal, c.at_tip))
        proximal = seg.centerline.proximal_px
        return MeasuredWire(centerline, s_mm, tuple(contacts),
                            self.plane.points_to_mm(proximal) if len(proximal) else
                            np.zeros((0, 2)))

    def _solve(self, measured: MeasuredWire, material: dict[str, Any]) -> InverseFit:
        """The inverse solve, warm from the previous frame when it has one."""
        return solve_frame(measured, material, self.kind, self._previous)

    def analyze(self, frame_gray: np.ndarray, index: int, t_s: float,
                rotation_deg: float | None = None) -> FrameResult:
        """Segment and solve one frame; rotation_deg: the robot's measured rotation of the wire
        then (turns the angled tip's rest curvature), None: the tip as in its profile."""
        t0 = time.perf_counter()
        # without a lens model the frame is measured as it is (no 2 MB copy a frame); it is
        # only read
        image = (self.calibration.undistort_image(frame_gray)
                 if self.calibration.camera_matrix is not None else np.asarray(frame_gray))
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
        t_interval = time.perf_counter()
        errors = frame_errors(measured, fit, seg.contacts, seg.centerline.points_px,
                              self.boundary, self.plane.mm_per_px_nominal, self.ei_tolerance)
        intervals = force_intervals(fit, measured, errors)
        result.interval_seconds = time.perf_counter() - t_interval
        result.position_sigma_mm = errors.position_mm
        contacts: list[dict[str, Any]] = []
        for force, contact_id, i, (lo, hi) in zip(forces, ids, used, intervals.tolist(),
                                                   strict=True):
            contacts.append({**force, "f_lo_N": lo, "f_hi_N": hi, "contact_id": contact_id,
                             "point_px": np.asarray(seg.contacts[i].point_px, float)})
        result.contacts = contacts
        result.shape_mm = world[:, :3]
        result.max_f_N = max((f["f_N"] for f in contacts), default=0.0)
        result.stress_MPa = solved.stress_MPa
        result.max_stress_MPa = solved.max_stress_MPa
        result.shape_rmse_mm, result.shape_maxe_mm = fit.rmse_mm, fit.maxe_mm
        if fit.maxe_mm > SHAPE_TOLERANCE_MM:
            result.status = SUSPECT
            result.message = (f"the model misses the measured wire by up to {fit.maxe_mm:.1f} mm"
                              f" (tolerance {SHAPE_TOLERANCE_MM:g} mm): its forces may be wrong")
        deflections = contact_deflections(fit.case)
        result.deflection_mm = float(deflections.mean()) if len(deflections) else math.nan
        result.seconds = time.perf_counter() - t0
        return result


def build_analyzer(roadmap_gray: np.ndarray, calibration: CalibrationConfig,
                   base_px: Sequence[float] | np.ndarray, guidewire: GuidewireConfig,
                   segmentation: SegmentationConfig, model: ModelConfig) -> FrameAnalyzer:
    """The FrameAnalyzer of a trial's settings (the one place `analyze`, the live loop and a
    settings change build it); raises for unusable settings."""
    material = guidewire.case_fields()
    if model.elements is not None:
        material["elements"] = model.elements
    return FrameAnalyzer(roadmap_gray, calibration.to_calibration(),
                         np.asarray(base_px, dtype=float), material, segmentation.params(),
                         model.contact, guidewire.tolerance)

"""`lumenforce analyze`: a recorded trial (video file or PNG folder) -> contacts.csv,
frames.csv, summary.json, plots and an optional overlay video."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lumenforce.io.trial_files import CONTACT_COLUMNS, FRAME_COLUMNS, WITH_FORCES, CsvLog

from ..core.calibration import Calibration
from ..errors import LumenForceError
from .config import load_trial_config
from .outputs import write_summary
from .overlay import OverlayWriter
from .pipeline import FrameAnalyzer, FrameResult, build_analyzer
from .telemetry import load_robot_track
from .video import FrameSizeError, VideoError, open_frames, read_image_gray


class AnalysisError(LumenForceError):
    """The trial cannot be analysed (bad input); rows already written stay on disk."""


def analyze_video(video: Path, config_path: Path, out_dir: Path, overlay: Path | None = None,
                  fps: float | None = None, progress: Callable[[int, int | None], None] | None
                  = None, warn: Callable[[str], None] = print) -> dict[str, Any]:
    """Analyse every frame; returns the summary. Raises LumenForceError for bad input."""
    config = load_trial_config(config_path)
    frames = open_frames(video, fps)
    if frames.fps_assumed:
        warn(f"{video}: no frame rate known, assuming {frames.fps:g} fps (use --fps)")
    seg = config.segmentation
    roadmap_source = str(seg.roadmap)
    if roadmap_source == "first_frame":
        roadmap = next(iter(frames))[2]
    else:
        roadmap = read_image_gray(Path(roadmap_source), "roadmap")
    if roadmap.shape != frames.size:
        raise AnalysisError(f"roadmap {roadmap_source} is {roadmap.shape[1]}x{roadmap.shape[0]} "
                            f"px but the frames are {frames.size[1]}x{frames.size[0]} px")
    track = (load_robot_track(config.robot.telemetry) if config.robot.telemetry is not None
             else None)
    analyzer = build_analyzer(roadmap, config.calibration, config.base.point_px,
                              config.guidewire, seg, config.model)
    if analyzer.roadmap_has_wire:
        warn(f"roadmap {roadmap_source} shows a wire ({int((analyzer.roadmap_wire > 0).sum())}"
             " px): its outline is left out of the vessel boundary, and walls it touches there "
             "are not seen; give an empty-vessel image as [segmentation] roadmap")
    if out_dir.exists() and not out_dir.is_dir():
        raise AnalysisError(f"--out {out_dir}: exists and is not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AnalysisError(f"--out {out_dir}: cannot be created ({exc.strerror or exc})"
                            ) from None
    per_frame: dict[str, list[float]] = {k: [] for k in (
        "t_s", "max_f_N", "length_mm", "deflection_mm", "shape_rmse_mm", "shape_maxe_mm")}
    statuses: list[str] = []
    contact_rows: list[dict[str, Any]] = []
    writer = OverlayWriter(overlay, frames.fps, frames.size) if overlay is not None else None
    failure: Exception | None = None
    with CsvLog(out_dir / "contacts.csv", CONTACT_COLUMNS) as contacts_log, \
            CsvLog(out_dir / "frames.csv", FRAME_COLUMNS) as frames_log:
        iterator = iter(frames)
        count = 0
        while True:
            try:
                index, t_s, gray = next(iterator)
            except StopIteration:
                break
            except FrameSizeError as exc:
                failure = AnalysisError(f"{exc} (the roadmap is {frames.size[1]}x"
                                        f"{frames.size[0]} px)")
                break
            except VideoError as exc:
                failure = exc
                break
            result = analyzer.analyze(gray, index, t_s, None if track is None
                                      else track.rotation_at(t_s))
            frames_log.write(result.frame_row())
            for row in result.contact_rows():
                contacts_log.write(row)
                contact_rows.append(row)
            for key, value in (("t_s", t_s), ("max_f_N", result.max_f_N),
                               ("length_mm", result.length_mm),
                               ("deflection_mm", result.deflection_mm),
                               ("shape_rmse_mm", result.shape_rmse_mm),
                               ("shape_maxe_mm", result.shape_maxe_mm)):
                per_frame[key].append(value)
            statuses.append(result.status)
            if writer is not None:
                _draw(writer, gray, result, analyzer)
            count += 1
            if progress is not None:
                progress(count, frames.frame_count)
    if writer is not None:
        writer.close()
    declared = frames.frame_count
    extra: dict[str, Any] = {"frames_declared": declared, "frames_decoded": count}
    if declared is not None and count < declared and failure is None:
        warn(f"{video}: only {count} of the {declared} frames the file declares could be "
             "decoded (a truncated or damaged video): the trial's end is missing")
        extra["truncated"] = True
    summary = write_summary(out_dir / "summary.json", per_frame["t_s"], per_frame["max_f_N"],
                            per_frame["length_mm"], per_frame["deflection_mm"],
                            per_frame["shape_rmse_mm"], per_frame["shape_maxe_mm"], frames.fps,
                            extra, statuses)
    _plots(out_dir, contact_rows, analyzer)
    if failure is not None:
        raise failure
    return summary


def _draw(writer: OverlayWriter, gray: np.ndarray, result: FrameResult,
          analyzer: FrameAnalyzer) -> None:
    seg = result.segmentation
    centerline = seg.centerline.points_px if seg is not None and seg.centerline.found else None
    contacts = []
    for c in result.contacts:
        direction = _mm_vector_to_px(analyzer.plane, c["point_px"], (c["fx_N"], c["fy_N"]))
        contacts.append((tuple(c["point_px"]), tuple(direction), c["f_N"], c["contact_id"]))
    label = f"frame {result.index}  {result.status}"
    if result.status in WITH_FORCES and not math.isnan(result.max_f_N):
        label += f"  max CF {result.max_f_N:.3f} N"
    writer.write(gray, centerline, analyzer.boundary.edges, contacts, label)


def _mm_vector_to_px(calibration: Calibration, point_px: np.ndarray, vector: tuple[float, float]
                     ) -> np.ndarray:
    """A vector of the mm frame as a pixel direction at point_px (inverse local Jacobian)."""
    p = np.asarray(point_px, dtype=float)
    probe = calibration.points_to_mm(np.array([p, p + (1.0, 0.0), p + (0.0, 1.0)]))
    jacobian = np.column_stack([probe[1] - probe[0], probe[2] - probe[0]])
    return np.linalg.solve(jacobian, np.asarray(vector, dtype=float))


def _plots(out_dir: Path, contact_rows: list[dict[str, Any]], analyzer: FrameAnalyzer) -> None:
    from .plots import plot_cf_map, plot_cf_tracks

    plot_cf_tracks(out_dir / "cf_tracks.png", contact_rows)
    plot_cf_map(out_dir / "cf_map.png", contact_rows, analyzer.boundary_mm)

"""`lumenforce analyze`: a recorded trial (video file or PNG folder) -> contacts.csv,
frames.csv, summary.json, plots and an optional overlay video."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lumenforce.io.trial_files import CONTACT_COLUMNS, FRAME_COLUMNS, WITH_FORCES, CsvLog

from ..core.calibration import Calibration
from ..errors import LumenForceError
from .config import TrialConfig, load_trial_config
from .outputs import write_summary
from .overlay import OverlayWriter
from .pipeline import FrameAnalyzer, FrameResult, build_analyzer
from .telemetry import RobotTrack, load_robot_track
from .video import FrameSizeError, FrameSource, VideoError, open_frames, read_image_gray


class AnalysisError(LumenForceError):
    """The trial cannot be analysed (bad input); rows already written stay on disk."""


PER_FRAME_KEYS = ("t_s", "max_f_N", "length_mm", "deflection_mm", "shape_rmse_mm",
                  "shape_maxe_mm")
"""The per-frame figures summary.json is computed from (FrameResult attributes)."""


@dataclass
class TrialSetup:
    """What analysing a trial's frames needs: its config, frames, analyzer and robot track."""

    config: TrialConfig
    frames: FrameSource
    analyzer: FrameAnalyzer
    track: RobotTrack | None
    video: Path


@dataclass
class TrialTally:
    """The analysed frames of a trial (or of a run of its frames), in order: their frames.csv
    and contacts.csv rows, the per-frame figures of the summary and the statuses."""

    frame_rows: list[dict[str, Any]] = field(default_factory=list)
    contact_rows: list[dict[str, Any]] = field(default_factory=list)
    per_frame: dict[str, list[float]] = field(
        default_factory=lambda: {k: [] for k in PER_FRAME_KEYS})
    statuses: list[str] = field(default_factory=list)

    def add(self, result: FrameResult) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """Keep one frame; returns its frames.csv row and contacts.csv rows."""
        row, contacts = result.frame_row(), result.contact_rows()
        self.frame_rows.append(row)
        self.contact_rows.extend(contacts)
        for key in PER_FRAME_KEYS:
            self.per_frame[key].append(getattr(result, key))
        self.statuses.append(result.status)
        return row, contacts

    def extend(self, other: TrialTally) -> None:
        """Append the frames of `other` (the next run of frames)."""
        self.frame_rows.extend(other.frame_rows)
        self.contact_rows.extend(other.contact_rows)
        for key in PER_FRAME_KEYS:
            self.per_frame[key].extend(other.per_frame[key])
        self.statuses.extend(other.statuses)

    @property
    def frames(self) -> int:
        return len(self.statuses)

    def write_results(self, out_dir: Path, fps: float, extra: dict[str, Any],
                      boundary_mm: np.ndarray) -> dict[str, Any]:
        """summary.json and the plots of these frames into out_dir; returns the summary."""
        p = self.per_frame
        summary = write_summary(out_dir / "summary.json", p["t_s"], p["max_f_N"],
                                p["length_mm"], p["deflection_mm"], p["shape_rmse_mm"],
                                p["shape_maxe_mm"], fps, extra, self.statuses)
        _plots(out_dir, self.contact_rows, boundary_mm)
        return summary

    def write_csvs(self, out_dir: Path) -> None:
        """frames.csv and contacts.csv of these frames into out_dir."""
        with CsvLog(out_dir / "contacts.csv", CONTACT_COLUMNS) as contacts_log, \
                CsvLog(out_dir / "frames.csv", FRAME_COLUMNS) as frames_log:
            for row in self.frame_rows:
                frames_log.write(row)
            for row in self.contact_rows:
                contacts_log.write(row)


def prepare_trial(video: Path, config: TrialConfig, fps: float | None = None,
                  warn: Callable[[str], None] = print) -> TrialSetup:
    """Open the frames and build the analyzer of a trial; raises LumenForceError for bad
    input (what `analyze` and each `batch` chunk start with)."""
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
    return TrialSetup(config, frames, analyzer, track, Path(video))


def analyzed_frames(setup: TrialSetup, start: int = 0, stop: int | None = None
                    ) -> Iterator[tuple[np.ndarray, FrameResult]]:
    """(gray, result) of frames start..stop-1 (to the end with None), analysed in order; a
    frame that cannot be read ends it with AnalysisError or VideoError."""
    frames, analyzer, track = setup.frames, setup.analyzer, setup.track
    iterator = frames.frames_from(start)
    index = start
    while stop is None or index < stop:
        try:
            index, t_s, gray = next(iterator)
        except StopIteration:
            return
        except FrameSizeError as exc:
            raise AnalysisError(f"{exc} (the roadmap is {frames.size[1]}x{frames.size[0]} px)"
                                ) from None
        yield gray, analyzer.analyze(gray, index, t_s, None if track is None
                                     else track.rotation_at(t_s))
        index += 1


def decoding_extra(video: Path, declared: int | None, decoded: int, failed: bool,
                   warn: Callable[[str], None]) -> dict[str, Any]:
    """summary.json's frames_declared, frames_decoded (and truncated, with a warning, where
    the file declared more frames than could be decoded)."""
    extra: dict[str, Any] = {"frames_declared": declared, "frames_decoded": decoded}
    if declared is not None and decoded < declared and not failed:
        warn(f"{video}: only {decoded} of the {declared} frames the file declares could be "
             "decoded (a truncated or damaged video): the trial's end is missing")
        extra["truncated"] = True
    return extra


def make_out_dir(out_dir: Path) -> None:
    """Create the output folder (AnalysisError naming it if it cannot be)."""
    if out_dir.exists() and not out_dir.is_dir():
        raise AnalysisError(f"--out {out_dir}: exists and is not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AnalysisError(f"--out {out_dir}: cannot be created ({exc.strerror or exc})"
                            ) from None


def analyze_video(video: Path, config_path: Path, out_dir: Path, overlay: Path | None = None,
                  fps: float | None = None, progress: Callable[[int, int | None], None] | None
                  = None, warn: Callable[[str], None] = print) -> dict[str, Any]:
    """Analyse every frame; returns the summary. Raises LumenForceError for bad input."""
    setup = prepare_trial(video, load_trial_config(config_path), fps, warn)
    frames, analyzer = setup.frames, setup.analyzer
    make_out_dir(out_dir)
    tally = TrialTally()
    writer = OverlayWriter(overlay, frames.fps, frames.size) if overlay is not None else None
    failure: Exception | None = None
    # rows are written as frames are analysed: what is done survives a later failure
    with CsvLog(out_dir / "contacts.csv", CONTACT_COLUMNS) as contacts_log, \
            CsvLog(out_dir / "frames.csv", FRAME_COLUMNS) as frames_log:
        try:
            for gray, result in analyzed_frames(setup):
                row, contacts = tally.add(result)
                frames_log.write(row)
                for contact in contacts:
                    contacts_log.write(contact)
                if writer is not None:
                    _draw(writer, gray, result, analyzer)
                if progress is not None:
                    progress(tally.frames, frames.frame_count)
        except (AnalysisError, VideoError) as exc:  # a frame of another size, or unreadable
            failure = exc
    if writer is not None:
        writer.close()
    extra = decoding_extra(video, frames.frame_count, tally.frames, failure is not None, warn)
    summary = tally.write_results(out_dir, frames.fps, extra, analyzer.boundary_mm)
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


def _plots(out_dir: Path, contact_rows: list[dict[str, Any]], boundary_mm: np.ndarray) -> None:
    from .plots import plot_cf_map, plot_cf_tracks

    plot_cf_tracks(out_dir / "cf_tracks.png", contact_rows)
    plot_cf_map(out_dir / "cf_map.png", contact_rows, boundary_mm)

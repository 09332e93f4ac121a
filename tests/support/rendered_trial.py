"""A trial of rendered frames of a scene with known loads, as `lumenforce analyze` reads it."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from lumenforce.io.trial_files import trial_toml
from lumenforce.sim.render import RenderStyle, render_frame, render_roadmap


def write_trial(folder: Path, scene, frames: int = 4, seed: int = 0,
                contact: str = "wall", profile: str = "stiff-035") -> tuple[Path, Path]:
    """PNG frames (each with its own sensor noise), an empty-vessel roadmap and a trial.toml
    for the scene: (frame folder, trial.toml)."""
    style = RenderStyle(size_px=scene.size_px)
    rng = np.random.default_rng(seed)
    video = folder / "frames"
    video.mkdir(parents=True)
    for k in range(frames):
        cv2.imwrite(str(video / f"frame_{k:04d}.png"),
                    render_frame(scene.wire_px, list(scene.walls_px), style, rng))
    cv2.imwrite(str(folder / "roadmap.png"), render_roadmap(list(scene.walls_px), style, rng))
    config = folder / "trial.toml"
    config.write_text(trial_toml(scene.mm_per_px, tuple(scene.base_px), profile,
                                 roadmap="roadmap.png", contact=contact))
    return video, config

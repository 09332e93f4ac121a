"""The setup panel's uploads in a real Chromium: checkerboard images calibrated by the
service, a calibration JSON as `lumenforce calibrate` writes it, and a roadmap image; each
one's effect (or the refusal naming the cause) shown beside it, read-only for a viewer."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from lumenforce.core.calibration import Calibration
from lumenforce.io.calibration_json import save_calibration
from tests.core.test_calibration import H_MM_TO_PX, render_board_homography

pytestmark = pytest.mark.browser


def by_id(page: Any, name: str) -> Any:
    return page.get_by_test_id(name)


def wait_text(locator: Any, *parts: str, timeout_s: float = 30.0) -> str:
    deadline = time.monotonic() + timeout_s
    while True:
        text = locator.inner_text()
        if all(p in text for p in parts):
            return text
        assert time.monotonic() < deadline, f"{parts!r} not all in {text!r}"
        time.sleep(0.05)  # polling with a deadline


def test_the_operator_calibrates_from_images_and_uploads_a_calibration_and_a_roadmap(
        dashboard, service, tmp_path: Path):
    api = service.api("operator")
    calibration0 = api.get("/api/config/calibration").json()
    roadmap0 = api.get("/api/config/roadmap").json()
    size = (roadmap0["width_px"], roadmap0["height_px"])
    fit = min(size[0] / 640, size[1] / 480)  # the board drawn to fit this camera's frames
    board = tmp_path / "board-0.png"
    cv2.imwrite(str(board), render_board_homography(np.diag([fit, fit, 1.0]) @ H_MM_TO_PX,
                                                    size=size))
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full(size[::-1], 255, np.uint8))
    viewer = dashboard("viewer").page
    viewer.locator('[data-testid="setup-panel"][data-loaded="true"]').wait_for(timeout=15_000)
    for control in ("setup-checkerboard-files", "setup-checkerboard-run",
                    "setup-calibration-file", "setup-roadmap-file"):
        assert by_id(viewer, control).is_disabled(), control
    page = dashboard("operator").page
    page.locator('[data-testid="setup-panel"][data-loaded="true"]').wait_for(timeout=15_000)
    page.locator('[data-testid="setup-roadmap-image"][data-loaded="true"]').wait_for(
        timeout=15_000)
    effect = by_id(page, "setup-calibration-effect")
    try:
        # checkerboard images: calibrated by the service, the result in use and said so
        by_id(page, "setup-checkerboard-files").set_input_files(str(board))
        by_id(page, "setup-checkerboard-board").fill("9x6")
        by_id(page, "setup-checkerboard-square").fill("10")
        by_id(page, "setup-checkerboard-run").click()
        text = wait_text(effect, "calibrated from 1 image", "reprojection RMS",
                         "no lens model", "file checkerboard-")
        used = api.get("/api/config/calibration").json()
        assert used["kind"] == "file" and Path(used["file"]).name.startswith("checkerboard-")
        assert f"{used['mm_per_px_nominal']:.4f} mm/px" in text
        assert used["mm_per_px_nominal"] == pytest.approx(1 / (3.0 * fit), rel=0.1)
        # no board in the image: refused naming the image, the calibration kept
        by_id(page, "setup-checkerboard-files").set_input_files(str(blank))
        by_id(page, "setup-checkerboard-run").click()
        wait_text(effect, "not applied", "not found in blank.png")
        assert api.get("/api/config/calibration").json() == used
        # a calibration JSON in the format `lumenforce calibrate` writes
        made = tmp_path / "bench-cal.json"
        save_calibration(made, Calibration(np.diag([0.4, 0.4, 1.0]), image_size=size))
        by_id(page, "setup-calibration-file").set_input_files(str(made))
        wait_text(effect, "from bench-cal.json", "0.4000 mm/px")
        assert api.get("/api/config/calibration").json()["kind"] == "file"
        # the roadmap: an image at the camera's size is used, with its thumbnail
        empty = tmp_path / "empty-vessel.png"
        empty.write_bytes(api.get("/api/config/roadmap/image").content)
        by_id(page, "setup-roadmap-file").set_input_files(str(empty))
        roadmap_effect = by_id(page, "setup-roadmap-effect")
        wait_text(roadmap_effect, "uploaded empty-vessel.png", f"{size[0]}×{size[1]} px")
        source = api.get("/api/config/roadmap").json()["source"]
        assert Path(source).name.startswith("empty-vessel-") and Path(source).is_file()
        # ... and one of another size is refused naming both sizes
        small = tmp_path / "small.png"
        cv2.imwrite(str(small), np.full((100, 160), 90, np.uint8))
        by_id(page, "setup-roadmap-file").set_input_files(str(small))
        wait_text(roadmap_effect, "not applied", "160x100", f"{size[0]}x{size[1]}")
        assert api.get("/api/config/roadmap").json()["source"] == source
    finally:
        api.put("/api/config/calibration", json={"mm_per_px": calibration0["mm_per_px"]})
        api.post("/api/config/roadmap")

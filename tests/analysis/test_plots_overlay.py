"""PNG plots (size, content) and the overlay video (readable, frame count, colours)."""

import csv

import cv2
import numpy as np
import pytest

from lumenforce.analysis.overlay import BLUE, GREEN, RED, YELLOW, OverlayError, OverlayWriter
from lumenforce.analysis.plots import plot_cf_map, plot_cf_tracks
from lumenforce.io.trial_files import CONTACT_COLUMNS, CsvLog, OutputError


def _contacts():
    rows = []
    for frame in range(30):
        for cid in (1, 2):
            if cid == 2 and 10 <= frame < 15:
                continue  # contact 2 lost for a while
            rows.append({"frame": frame, "t_s": frame / 30, "contact_id": cid, "s_mm": 5.0 * cid,
                         "x_mm": 10 + 0.3 * frame, "y_mm": 4.6 if cid == 1 else 20.9,
                         "f_N": 0.05 * cid + 0.02 * np.sin(frame / 4)})
    return rows


def _wall():
    x = np.linspace(0, 30, 400)
    return np.r_[np.c_[x, np.full_like(x, 4.5)], np.c_[x, np.full_like(x, 21.0)]]


def _png(path, shape):
    assert path.stat().st_size > 5000
    img = cv2.imread(str(path))
    assert img is not None and img.shape == shape
    return img


def _count(img, bgr, tol=12):
    return int(np.sum(np.all(np.abs(img.astype(int) - bgr) <= tol, axis=2)))


def test_cf_tracks_png(tmp_path):
    frames = [{"frame": k, "t_s": k / 30, "max_f_N": "" if k == 3 else 0.15} for k in range(30)]
    plot_cf_tracks(tmp_path / "a.png", _contacts(), frames)
    img = _png(tmp_path / "a.png", (540, 960, 3))
    assert _count(img, (180, 119, 31)) > 200  # C0 track of contact 1 (#1f77b4)
    plot_cf_tracks(tmp_path / "b.png", _contacts(), size_px=(640, 480))
    _png(tmp_path / "b.png", (480, 640, 3))


def test_cf_tracks_from_csv_strings_and_empty(tmp_path):
    path = tmp_path / "contacts.csv"
    with CsvLog(path, CONTACT_COLUMNS) as log:
        for row in _contacts():
            log.write(row)
    with path.open(encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    plot_cf_tracks(tmp_path / "a.png", rows)
    _png(tmp_path / "a.png", (540, 960, 3))
    plot_cf_tracks(tmp_path / "empty.png", [])
    _png(tmp_path / "empty.png", (540, 960, 3))


def test_cf_map_png(tmp_path):
    plot_cf_map(tmp_path / "map.png", _contacts(), _wall())
    img = _png(tmp_path / "map.png", (800, 800, 3))
    assert _count(img, (0, 0, 128), tol=30) > 20  # jet's top colour: the strongest contacts
    plot_cf_map(tmp_path / "none.png", [], _wall(), size_px=(600, 500))
    _png(tmp_path / "none.png", (500, 600, 3))


def test_plot_to_missing_folder(tmp_path):
    with pytest.raises(OutputError, match="nodir"):
        plot_cf_map(tmp_path / "nodir" / "map.png", _contacts(), _wall())


H, W = 120, 160


def _scene():
    frame = np.full((H, W), 90, np.uint8)
    mask = np.zeros((H, W), np.uint8)
    mask[20, :] = mask[100, :] = 255
    line = np.c_[np.linspace(10, 150, 40), np.full(40, 60.0)]
    contacts = [((80.0, 25.0), (0.0, 1.0), 0.1, 1), ((120.0, 95.0), (0.0, -1.0), 0.0, 2)]
    return frame, line, mask, contacts


def _dominant(pixel, bgr):
    """The pixel is close to the colour ``bgr`` (antialiased lines blend a little)."""
    return int(np.max(np.abs(pixel.astype(int) - bgr))) <= 40


def test_render_colours(tmp_path):
    frame, line, mask, contacts = _scene()
    with OverlayWriter(tmp_path / "o.mp4", 20.0, (H, W), arrow_px_per_N=200.0) as writer:
        out = writer.render(frame, line, mask, contacts, label="frame 0")
        assert writer.frames_written == 0
    assert out.shape == (H, W, 3) and out.dtype == np.uint8
    assert tuple(out[100, 5]) == BLUE
    assert tuple(out[0, 0]) == (90, 90, 90)
    assert _dominant(out[60, 30], GREEN) and _dominant(out[60, 100], GREEN)
    assert _dominant(out[25, 80 - 6], RED)  # circle of radius 6 px around the contact
    assert _dominant(out[25, 80 + 6], RED)
    # 0.1 N * 200 px/N = 20 px arrow from (80, 25) downwards; contact 2 (0 N) has none
    assert _dominant(out[40, 80], YELLOW) and not _dominant(out[50, 80], YELLOW)
    assert not _dominant(out[85, 120], YELLOW)


def test_overlay_video_readable(tmp_path):
    path = tmp_path / "overlay.mp4"
    frame, line, mask, contacts = _scene()
    with OverlayWriter(path, 20.0, (H, W)) as writer:
        for k in range(9):
            writer.write(frame, line + [0, k], mask, contacts, label=f"frame {k}")
        assert writer.frames_written == 9
    cap = cv2.VideoCapture(str(path))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(20.0)
    n, first = 0, None
    while True:
        ok, img = cap.read()
        if not ok:
            break
        first = img if first is None else first
        n += 1
    cap.release()
    assert n == 9 and first.shape == (H, W, 3)
    b, g, r = (int(v) for v in first[60, 30])  # the green wire survives compression
    assert g > 150 and b < 100 and r < 100


def test_overlay_errors(tmp_path):
    with pytest.raises(OverlayError, match="nodir"):
        OverlayWriter(tmp_path / "nodir" / "o.mp4", 20.0, (H, W))
    frame, line, mask, contacts = _scene()
    with OverlayWriter(tmp_path / "o.mp4", 20.0, (H, W)) as writer:
        writer.write(frame)
        with pytest.raises(OverlayError, match="frame 1: frame size 60x160 differs"):
            writer.write(frame[:60])
        with pytest.raises(OverlayError, match="boundary mask"):
            writer.write(frame, line, mask[:, :10])
    with pytest.raises(OverlayError, match="closed"):
        writer.write(frame)

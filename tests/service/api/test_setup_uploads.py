"""The setup panel's uploads over REST: checkerboard images calibrated by the code of
`lumenforce calibrate`, a calibration JSON, and a roadmap image; each kept in the data folder,
used at once, written back by persist, and refused with the cause named (nothing kept)."""

import json
import tomllib
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from lumenforce.core.calibration import Calibration, calibrate_checkerboard
from lumenforce.io.calibration_json import load_calibration, save_calibration
from lumenforce.service.auth import Role
from lumenforce.service.runtime import Runtime
from tests.core.test_calibration import (
    BOARD,
    H_MM_TO_PX,
    SQUARE_MM,
    render_board_homography,
)
from tests.service.api.conftest import Service, TestClient, make_runtime, wait_monitoring

FRAME_SIZE = (960, 540)  # the API rig's twin frames (width, height) px


@pytest.fixture(scope="module")
def setup_service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Service]:
    """A service with room for image uploads, started with a RIG.toml (persist writes it)."""
    from lumenforce.service.app import create_app

    data_dir = tmp_path_factory.mktemp("setup")
    runtime = make_runtime(data_dir, server={"max_upload_bytes": 5_000_000})
    runtime.config_path = data_dir / "RIG.toml"
    runtime.config_path.write_text("# the rig\n[safety]\ncf_limit_N = 0.3\n", encoding="utf-8")
    with TestClient(create_app(runtime, frontend_dir=None), raise_server_exceptions=False) as c:
        wait_monitoring(runtime)
        yield Service(c, runtime)


@pytest.fixture
def svc(setup_service: Service) -> Iterator[Service]:
    """The service, its twin calibration and roadmap given back after each test."""
    runtime = setup_service.runtime
    yield setup_service
    runtime.set_calibration({"mm_per_px": 0.4})
    runtime.recapture_roadmap()


def png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    assert ok
    return data.tobytes()


def kept(runtime: Runtime, folder: str) -> list[Path]:
    return sorted((runtime.data_dir / folder).glob("*")) if (runtime.data_dir / folder).exists() \
        else []


def board_mm() -> np.ndarray:
    nx, ny = BOARD
    return np.array([[i * SQUARE_MM, j * SQUARE_MM] for j in range(ny) for i in range(nx)])


def to_px(h: np.ndarray, pts_mm: np.ndarray) -> np.ndarray:
    p = np.column_stack([pts_mm, np.ones(len(pts_mm))]) @ h.T
    return p[:, :2] / p[:, 2:]


def post_boards(svc: Service, images: list[tuple[str, bytes]], role: Role = Role.operator,
                **query: object):
    return svc.client.post("/api/config/calibration/checkerboard",
                           params={"board": "9x6", "square_mm": SQUARE_MM, **query},
                           files=[("images", (n, d, "image/png")) for n, d in images],
                           headers=svc.auth(role))


def test_a_checkerboard_image_calibrates_the_rig_as_lumenforce_calibrate_does(
        svc: Service):
    image = render_board_homography(size=FRAME_SIZE)
    r = post_boards(svc, [("board-0.png", png(image))])
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["kind"] == "file" and body["source"] == "api"
    assert body["images"] == 1 and body["lens_model"] is False and body["board"] == [9, 6]
    assert body["rms_px"] < 0.5 and body["plane_rms_mm"] < 0.05
    # the kept file maps the board's corners (drawn through a known homography) to their mm
    path = Path(body["file"])
    assert path.parent == svc.runtime.data_dir / "calibrations" and path.is_file()
    cal = load_calibration(path)
    corners_px = to_px(H_MM_TO_PX, board_mm())
    assert np.abs(cal.points_to_mm(corners_px) - cal.points_to_mm(corners_px)[0]
                  - (board_mm() - board_mm()[0])).max() < 0.05
    # the same images through the CLI's code give the same calibration
    same = calibrate_checkerboard([image], BOARD, SQUARE_MM).calibration
    np.testing.assert_allclose(cal.homography, same.homography, rtol=1e-9, atol=1e-12)
    got = svc.client.get("/api/config/calibration", headers=svc.auth(Role.viewer)).json()
    assert got["kind"] == "file" and got["file"] == str(path)
    assert got["mm_per_px_nominal"] == pytest.approx(body["mm_per_px_nominal"])
    # frames go on being analysed with it
    seen = svc.runtime.loop.last_published_s
    wait_for(lambda: svc.runtime.loop.last_published_s != seen)


def wait_for(condition, timeout_s: float = 30.0) -> None:
    import time

    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.02)  # polling with a deadline


def test_persist_names_the_uploaded_calibration_and_roadmap(svc: Service):
    r = post_boards(svc, [("b.png", png(render_board_homography(size=FRAME_SIZE)))])
    assert r.status_code == 200, r.text
    roadmap = svc.runtime.twin.roadmap()
    up = svc.client.put("/api/config/roadmap?name=empty.png", content=png(roadmap),
                        headers={**svc.auth(Role.operator), "Content-Type": "image/png"})
    assert up.status_code == 200, up.text
    written = svc.client.post("/api/config/persist", headers=svc.auth(Role.operator))
    assert written.status_code == 200, written.text
    rig = tomllib.loads(svc.runtime.config_path.read_text(encoding="utf-8"))
    assert rig["calibration"]["file"] == r.json()["file"]
    assert rig["segmentation"]["roadmap"] == up.json()["source"]
    assert Path(rig["segmentation"]["roadmap"]).is_file()


def test_boards_from_another_camera_size_are_refused_naming_the_image(svc: Service):
    other = render_board_homography(size=(640, 480))
    before = kept(svc.runtime, "calibrations")
    r = post_boards(svc, [("b.png", png(render_board_homography(size=FRAME_SIZE))),
                          ("phone.png", png(other))])
    assert r.status_code == 422, r.text
    assert "phone.png" in r.json()["detail"] and "640x480" in r.json()["detail"]
    assert "960x540" in r.json()["detail"]
    assert kept(svc.runtime, "calibrations") == before


@pytest.mark.parametrize(("images", "query", "code", "words"), [
    ([("white.png", "blank")], {}, 400, ["not found in white.png", "9x6"]),
    ([("junk.png", b"not an image")], {}, 400, ["junk.png", "cannot read image"]),
    ([("b.png", "board")], {"board": "9by6"}, 400, ["board", "9x6"]),
    ([("b.png", "board")], {"square_mm": 0}, 422, ["square_mm"]),
    ([], {}, 422, ["images"]),
])
def test_bad_checkerboard_uploads_name_the_cause_and_keep_nothing(svc: Service, images, query,
                                                                  code, words):
    board = png(render_board_homography(size=FRAME_SIZE))
    blank = png(np.full(FRAME_SIZE[::-1], 255, np.uint8))
    parts = [(n, {"blank": blank, "board": board}.get(d, d)) for n, d in images]
    before = (kept(svc.runtime, "calibrations"), svc.runtime.calibration_info())
    if parts:
        r = post_boards(svc, parts, **query)
    else:  # a multipart form without the images field
        r = svc.client.post("/api/config/calibration/checkerboard",
                            files=[("other", ("x.txt", b"x", "text/plain"))],
                            headers=svc.auth(Role.operator))
    assert r.status_code == code, r.text
    for word in words:
        assert word in r.json()["detail"]
    assert (kept(svc.runtime, "calibrations"), svc.runtime.calibration_info()) == before


def test_checkerboards_need_a_form_and_the_operator(svc: Service):
    board = png(render_board_homography(size=FRAME_SIZE))
    r = svc.client.post("/api/config/calibration/checkerboard", content=board,
                        headers={**svc.auth(Role.operator), "Content-Type": "image/png"})
    assert r.status_code == 415 and "multipart/form-data" in r.json()["detail"]
    assert post_boards(svc, [("b.png", board)], role=Role.viewer).status_code == 403


def test_a_calibration_json_upload_is_read_as_a_calibration_file_is(svc: Service,
                                                                   tmp_path: Path):
    h = np.array([[0.25, 0.01, -3.0], [-0.01, 0.25, 2.0], [0.0, 0.0, 1.0]])
    source = tmp_path / "made.json"
    save_calibration(source, Calibration(h, image_size=FRAME_SIZE))
    r = svc.client.put("/api/config/calibration/file?name=made.json",
                       content=source.read_bytes(),
                       headers={**svc.auth(Role.operator), "Content-Type": "application/json"})
    assert r.status_code == 200, r.text
    assert r.json()["kind"] == "file"
    np.testing.assert_array_equal(load_calibration(r.json()["file"]).homography,
                                  load_calibration(source).homography)
    assert r.json()["mm_per_px_nominal"] == pytest.approx(0.25, rel=0.01)


@pytest.mark.parametrize(("text", "code", "words"), [
    ("{not json", 400, ["calibration upload x.json", "not valid JSON", "line 1"]),
    ('{"camera_matrix": null}', 400, ["homography_px_to_mm", "missing"]),
    ('{"homography_px_to_mm": [[1, 0], [0, 1]]}', 400, ["homography_px_to_mm", "3, 3"]),
    ('{"homography_px_to_mm": [[0.2,0,0],[0,0.2,0],[0,0,1]], "image_size": [640, 480]}', 422,
     ["image_size", "640x480", "960x540"]),
])
def test_a_bad_calibration_json_names_the_key_and_keeps_nothing(svc: Service, text, code,
                                                                words):
    before = (kept(svc.runtime, "calibrations"), svc.runtime.calibration_info())
    r = svc.client.put("/api/config/calibration/file?name=x.json", content=text.encode(),
                       headers={**svc.auth(Role.operator), "Content-Type": "application/json"})
    assert r.status_code == code, r.text
    for word in words:
        assert word in r.json()["detail"], r.json()["detail"]
    assert (kept(svc.runtime, "calibrations"), svc.runtime.calibration_info()) == before


def test_an_uploaded_roadmap_is_used_and_its_walls_sent(svc: Service):
    roadmap = svc.runtime.twin.roadmap()
    with svc.client.websocket_connect(f"/ws/live?token={svc.token(Role.viewer)}") as ws:
        r = svc.client.put("/api/config/roadmap?name=empty%20vessel.png", content=png(roadmap),
                           headers={**svc.auth(Role.operator), "Content-Type": "image/png"})
        assert r.status_code == 200, r.text
        body = r.json()
        assert (body["width_px"], body["height_px"]) == FRAME_SIZE and body["wire_px"] == 0
        path = Path(body["source"])
        assert path.parent == svc.runtime.data_dir / "roadmaps" and path.suffix == ".png"
        np.testing.assert_array_equal(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), roadmap)
        np.testing.assert_array_equal(svc.runtime.settings.roadmap, roadmap)
        shown = svc.client.get("/api/config/roadmap/image", headers=svc.auth(Role.viewer))
        assert shown.headers["content-type"] == "image/png"
        np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(shown.content, np.uint8),
                                                   cv2.IMREAD_GRAYSCALE), roadmap)
        assert svc.client.get("/api/config/roadmap",
                              headers=svc.auth(Role.viewer)).json() == body
        for _ in range(200):  # messages until the hello, frames ... (bounded)
            message = json.loads(ws.receive_text())
            if message.get("type") == "frame":
                break
        assert message["type"] == "frame"


@pytest.mark.parametrize(("data", "kind", "code", "words"), [
    ("small", "image/png", 422, ["roadmap upload r.png", "320x200", "960x540"]),
    (b"\x89PNG broken", "image/png", 400, ["roadmap upload r.png", "not a readable image"]),
    (b"", "image/png", 400, ["empty upload"]),
    ("small", "text/plain", 415, ["image/png"]),
])
def test_a_bad_roadmap_upload_names_the_cause_and_keeps_the_roadmap(svc: Service, data, kind,
                                                                   code, words):
    body = png(np.full((200, 320), 90, np.uint8)) if data == "small" else data
    before, files = svc.runtime.settings.roadmap, kept(svc.runtime, "roadmaps")
    r = svc.client.put("/api/config/roadmap?name=r.png", content=body,
                       headers={**svc.auth(Role.operator), "Content-Type": kind})
    assert r.status_code == code, r.text
    for word in words:
        assert word in r.json()["detail"], r.json()["detail"]
    assert svc.runtime.settings.roadmap is before
    assert kept(svc.runtime, "roadmaps") == files

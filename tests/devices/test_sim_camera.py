"""SimulatedCamera: frame times at 1/fps, newest wins, dropped-frame count."""

from __future__ import annotations

import numpy as np
import pytest

from lumenforce.devices import Camera, DeviceStateError, DeviceValueError, SimulatedCamera

SIZE = (48, 64)


def clock_image(t_s: float) -> np.ndarray:
    """An image that encodes the render time (ms, mod 256) so tests can see what was rendered."""
    return np.full(SIZE, int(round(t_s * 1000)) % 256, dtype=np.uint8)


def test_implements_protocol_with_defaults() -> None:
    camera = SimulatedCamera(lambda t: np.zeros((1080, 1920), np.uint8))
    assert isinstance(camera, Camera)
    assert camera.fps == 30.0 and camera.size_px == (1080, 1920)
    assert camera.grab() is None


def test_frames_at_one_over_fps_when_grabbed_every_frame() -> None:
    rendered: list[float] = []

    def render(t_s: float) -> np.ndarray:
        rendered.append(t_s)
        return clock_image(t_s)

    camera = SimulatedCamera(render, fps=25.0, size_px=SIZE)
    frames = []
    for step in range(1, 51):
        camera.advance_to(step * 0.02)  # 50 Hz polling of a 25 fps camera
        frame = camera.grab()
        if frame is not None:
            frames.append(frame)
    assert [f.index for f in frames] == list(range(25))
    np.testing.assert_allclose([f.t_s for f in frames], np.arange(1, 26) / 25.0, atol=1e-12)
    assert rendered == [f.t_s for f in frames]  # rendered at the exposure time
    assert frames[3].image[0, 0] == clock_image(frames[3].t_s)[0, 0]
    assert frames[3].image.shape == SIZE and frames[3].image.dtype == np.uint8
    assert not frames[3].image.flags.writeable
    assert camera.dropped_frames == 0


def test_newest_wins_and_dropped_frames_are_counted() -> None:
    camera = SimulatedCamera(clock_image, fps=30.0, size_px=SIZE)
    assert camera.advance_to(0.5) == 15
    frame = camera.grab()
    assert frame is not None
    assert frame.index == 14 and frame.t_s == pytest.approx(0.5)
    assert camera.dropped_frames == 14
    assert camera.grab() is None  # nothing new since
    camera.advance_to(0.51)
    assert camera.grab() is None  # next frame is due at 16/30 s = 0.5333 s
    camera.advance_to(0.6)
    frame = camera.grab()
    assert frame is not None and frame.index == 17 and frame.t_s == pytest.approx(18 / 30)
    assert camera.dropped_frames == 14 + 2
    assert "16 frames dropped" in camera.status().message


def test_bad_render_and_clock_errors_name_the_cause() -> None:
    camera = SimulatedCamera(lambda t: np.zeros((10, 10), np.float32), fps=10.0, size_px=SIZE)
    camera.advance_to(1.0)
    with pytest.raises(DeviceValueError, match="render"):
        camera.grab()
    with pytest.raises(DeviceStateError, match="back"):
        camera.advance_to(0.5)
    with pytest.raises(DeviceValueError, match="fps"):
        SimulatedCamera(clock_image, fps=-1.0)


def test_wait_frame_wakes_when_the_clock_makes_a_frame_due() -> None:
    """wait_frame blocks on the caller's clock, not on time: a frame made due from another
    thread wakes it, and with nothing due it gives up after its timeout."""
    import threading

    camera = SimulatedCamera(lambda t: np.zeros((4, 6), np.uint8), fps=10.0, size_px=(4, 6),
                             start_unix_s=1000.0)
    assert camera.wait_frame(0.0) is False
    woke = threading.Event()
    waiter = threading.Thread(target=lambda: camera.wait_frame(60.0) and woke.set())
    waiter.start()
    camera.advance_to(0.1)
    waiter.join(60.0)
    assert woke.is_set()
    frame = camera.grab()
    assert frame is not None and camera.captured_unix_s(frame) == pytest.approx(1000.1)
    assert camera.wait_frame(0.0) is False  # grabbed: nothing waits any more

"""CameraBackend publishing JPEG frames from a video file over an embedded Zenoh session."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
import zenoh

from interfaces.keys import Keys
from interfaces.messages import ImageHeader, decode
from interfaces.session import attachment_bytes, open_session, payload_bytes
from perception.camera import CameraBackend, CameraSettings, CameraUnavailable

W, H = 160, 120


@pytest.fixture()
def session() -> Iterator[zenoh.Session]:
    s = open_session()
    yield s
    s.close()  # type: ignore[no-untyped-call]


@pytest.fixture()
def video(tmp_path: Path) -> Path:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (W, H))
    assert writer.isOpened()
    for i in range(12):
        frame = np.zeros((H, W, 3), np.uint8)
        frame[:, : 10 * (i + 1)] = (0, 0, 255)  # a red bar that grows each frame
        writer.write(frame)
    writer.release()
    return path


def test_video_frames_are_published_as_decodable_jpeg(session: zenoh.Session, video: Path) -> None:
    keys = Keys(robot_id="camtest")
    got: list[tuple[np.ndarray, ImageHeader]] = []
    lock = threading.Lock()

    def on_image(sample: zenoh.Sample) -> None:
        header = decode(ImageHeader, attachment_bytes(sample) or b"")
        img = cv2.imdecode(np.frombuffer(payload_bytes(sample), np.uint8), cv2.IMREAD_COLOR)
        assert img is not None, "payload is not a JPEG"
        with lock:
            got.append((img, header))

    _sub = session.declare_subscriber(keys.camera, on_image)
    settings = CameraSettings(device=str(video), fps=50.0, hfov_deg=90.0)
    with CameraBackend(settings, session, keys):
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            with lock:
                if len(got) >= 5:
                    break
            time.sleep(0.01)  # polling with a deadline
    assert len(got) >= 5
    img, header = got[0]
    assert img.shape == (H, W, 3)
    assert (header.width, header.height, header.hfov_deg) == (W, H, 90.0)
    assert [h.seq for _, h in got[:5]] == [0, 1, 2, 3, 4]
    # The content survives: frame 0 is red in its first 10 columns, black beyond.
    assert img[:, :8, 2].mean() > 200 and img[:, 20:, :].mean() < 20
    assert got[4][0][:, :45, 2].mean() > 200


def test_capture_on_demand_returns_the_jpeg_it_published(
    session: zenoh.Session, video: Path
) -> None:
    cam = CameraBackend(CameraSettings(device=str(video)), session, Keys(robot_id="camtest2"))
    try:
        shot = cam.capture()
    finally:
        cam.close()
    assert shot is not None
    jpeg, header = shot
    assert jpeg.startswith(b"\xff\xd8") and header.seq == 0


def test_unopenable_device_is_a_clear_error(session: zenoh.Session, tmp_path: Path) -> None:
    with pytest.raises(CameraUnavailable, match="cannot be opened"):
        CameraBackend(CameraSettings(device=str(tmp_path / "nope.avi")), session, Keys())


def test_settings_are_validated_naming_the_field() -> None:
    with pytest.raises(ValueError, match="jpeg_quality"):
        CameraSettings(jpeg_quality=0)
    with pytest.raises(ValueError, match="fps"):
        CameraSettings(fps=0)

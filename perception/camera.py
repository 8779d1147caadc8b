"""The robot's RGB camera as a Zenoh publisher: JPEG payloads with an ``ImageHeader``.

``cv2.VideoCapture`` opens a V4L2 index (``0``), a device path, a stream URL or a
video file (tests use one). Frames are JPEG-encoded and published on
``keys.camera`` at the configured rate, the simulator's exact format; health goes
to ``keys.health("camera")``. A device that cannot be opened at start is a clear
:class:`CameraUnavailable` error; one that stops delivering later is reopened.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import zenoh
from numpy.typing import NDArray
from pydantic import Field

from interfaces.keys import Keys
from interfaces.messages import Health, ImageHeader, Pose
from interfaces.validation import Document, StrictFloat, StrictInt, StrictStr

log = logging.getLogger(__name__)


class CameraUnavailable(RuntimeError):
    """The camera device cannot be opened."""


class CameraSettings(Document):
    """The robot's camera (config section ``camera``)."""

    device: StrictInt | StrictStr = 0
    """A V4L2 index, or a path / URL that cv2.VideoCapture accepts (a video file too)."""
    width: StrictInt = Field(default=640, ge=16, le=8192, json_schema_extra={"unit": "px"})
    """Frame width asked of a V4L2 device."""
    height: StrictInt = Field(default=480, ge=16, le=8192, json_schema_extra={"unit": "px"})
    """Frame height asked of a V4L2 device."""
    fps: StrictFloat = Field(default=5.0, ge=0.1, le=120)
    """Frames published per second."""
    jpeg_quality: StrictInt = Field(default=85, ge=1, le=100)
    """JPEG quality of the published frames."""
    hfov_deg: StrictFloat = Field(default=69.0, ge=1, le=360)
    """Horizontal field of view."""
    max_read_failures: StrictInt = Field(default=5, ge=1, le=10_000)
    """Consecutive failed reads before the device is closed and reopened."""
    reopen_backoff_s: StrictFloat = Field(default=1.0, gt=0, le=3600)
    """Wait between reopen attempts."""
    component: StrictStr = Field(default="camera", pattern=r"^[A-Za-z0-9_-]{1,64}$")
    """Its name in ``health/<component>``."""


def encode_jpeg(frame: NDArray[np.uint8], quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", frame, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError(f"frame of shape {frame.shape} could not be JPEG-encoded")
    return bytes(buf.tobytes())


class CameraBackend:
    """Capture, encode and publish camera frames; ``capture()`` gives one on demand."""

    def __init__(
        self,
        settings: CameraSettings,
        session: zenoh.Session,
        keys: Keys,
        pose_source: Callable[[], Pose | None] | None = None,
    ) -> None:
        self.settings = settings
        self._pose_source = pose_source
        self._pub = session.declare_publisher(keys.camera)
        self._health_pub = session.declare_publisher(
            keys.health(settings.component), encoding=zenoh.Encoding.APPLICATION_JSON
        )
        self._cap: Any = None
        self._cap_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._seq = 0
        self._failures = 0
        self.counters: dict[str, int] = {"frames": 0, "read_failures": 0, "reopens": 0}
        self._state: str = "dead"
        self._open()  # fail loudly now rather than publish nothing later

    def _open(self) -> None:
        cap = cv2.VideoCapture(self.settings.device)
        if not cap.isOpened():
            cap.release()
            raise CameraUnavailable(
                f"camera device {self.settings.device!r} cannot be opened "
                "(no such device, no permission, or an unsupported format)"
            )
        if isinstance(self.settings.device, int):
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.settings.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.settings.height)
            cap.set(cv2.CAP_PROP_FPS, self.settings.fps)
        with self._cap_lock:
            self._cap = cap
        self._failures = 0
        self._set_state("ok", "")

    def _release(self) -> None:
        with self._cap_lock:
            cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()

    def capture(self) -> tuple[bytes, ImageHeader] | None:
        """Read, encode and publish one frame; None when the read failed."""
        with self._cap_lock:
            ok, frame = self._cap.read() if self._cap is not None else (False, None)
        if not ok or frame is None:
            self._failures += 1
            self.counters["read_failures"] += 1
            return None
        self._failures = 0
        jpeg = encode_jpeg(frame, self.settings.jpeg_quality)
        header = ImageHeader(
            width=int(frame.shape[1]),
            height=int(frame.shape[0]),
            t=time.time(),
            seq=self._seq,
            hfov_deg=self.settings.hfov_deg,
            pose=self._pose_source() if self._pose_source is not None else None,
        )
        self._seq += 1
        self.counters["frames"] += 1
        self._pub.put(jpeg, attachment=header.encode())
        return jpeg, header

    # --- background publishing ------------------------------------------------------

    def start(self) -> None:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="camera", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def close(self) -> None:
        self.stop()
        self._release()
        self._pub.undeclare()  # type: ignore[no-untyped-call]
        self._health_pub.undeclare()  # type: ignore[no-untyped-call]

    def __enter__(self) -> CameraBackend:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        period = 1.0 / self.settings.fps
        next_t = time.monotonic()
        while not self._stop.is_set():
            if self.capture() is None and self._failures >= self.settings.max_read_failures:
                self._set_state("dead", f"{self._failures} reads failed; reopening")
                self._release()
                self.counters["reopens"] += 1
                try:
                    self._open()
                except CameraUnavailable as exc:
                    log.warning("camera: %s", exc)
                    self._stop.wait(self.settings.reopen_backoff_s)
                    continue
            next_t += period
            self._stop.wait(max(0.0, next_t - time.monotonic()))
            next_t = max(next_t, time.monotonic() - period)  # no burst after a stall

    def _set_state(self, state: str, message: str) -> None:
        if state == self._state:
            return
        self._state = state
        health = Health(
            component=self.settings.component,
            state="ok" if state == "ok" else "dead",
            t=time.time(),
            message=message,
            counters=dict(self.counters),
        )
        self._health_pub.put(health.encode())

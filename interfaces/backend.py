"""The backend interface skills act through, and its Zenoh client.

A backend is the robot's body: the real robot or the simulator. It serves
three queryables (``backend/info``, ``backend/step``, ``backend/capture``) and
publishes pose, audio and camera frames; skills only ever see this client, so
the same skill code drives either.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Protocol

import zenoh

from interfaces.keys import Keys
from interfaces.messages import (
    BackendInfo,
    ImageHeader,
    Pose,
    SemanticFrame,
    StepReply,
    StepRequest,
    decode,
)
from interfaces.session import JSON, attachment_bytes, payload_bytes
from interfaces.validation import clip

ACTIONS = ("turn_left", "turn_right", "forward", "listen")


class BackendError(RuntimeError):
    """The backend did not answer, or answered something unusable."""


class Backend(Protocol):
    def info(self) -> BackendInfo: ...

    def step(self, action: str) -> StepReply: ...

    def pose(self) -> Pose: ...

    def capture(self) -> tuple[bytes, ImageHeader]: ...


@dataclass
class ZenohBackend:
    """Backend client over Zenoh queries (blocking: call from skill worker threads)."""

    session: zenoh.Session
    keys: Keys
    timeout_s: float = 5.0

    def __post_init__(self) -> None:
        self._info: BackendInfo | None = None
        self._lock = threading.Lock()

    def _query(self, key: str, payload: bytes | None = None) -> tuple[bytes, bytes | None]:
        replies = self.session.get(key, payload=payload, encoding=JSON, timeout=self.timeout_s)
        for reply in replies:
            if reply.ok is None:
                err = reply.err.payload.to_string() if reply.err else "error"
                raise BackendError(f"{key}: {clip(err)}")
            return payload_bytes(reply.ok), attachment_bytes(reply.ok)
        raise BackendError(f"{key}: no backend answered within {self.timeout_s} s")

    def info(self, refresh: bool = False) -> BackendInfo:
        with self._lock:
            if self._info is None or refresh:
                data, _ = self._query(self.keys.backend_info)
                self._info = decode(BackendInfo, data)
            return self._info

    def step(self, action: str) -> StepReply:
        if action not in ACTIONS:
            raise ValueError(f"action: {action!r} is not one of {', '.join(ACTIONS)}")
        data, _ = self._query(self.keys.backend_step, StepRequest(action=action).encode())  # type: ignore[arg-type]
        return decode(StepReply, data)

    def pose(self) -> Pose:
        data, _ = self._query(self.keys.backend_pose)
        return decode(Pose, data)

    def capture(self) -> tuple[bytes, ImageHeader]:
        data, att = self._query(self.keys.backend_capture)
        if att is None:
            raise BackendError("capture: image without header")
        return data, decode(ImageHeader, att)

    def semantic_frame(self) -> SemanticFrame:
        """The simulator's privileged semantic + depth view (no real robot serves it)."""
        data, _ = self._query(self.keys.sim_semantic)
        return decode(SemanticFrame, data)

"""From audio frames to audio events: classify, check the trigger rules, estimate direction.

Two ways in, one pipeline:

- *step* (the simulator, or any backend whose "collect audio" is an action):
  the listen skill asks the backend to listen, waits for that window on
  ``sensor/audio`` and classifies it;
- *stream* (a microphone publishing continuously): every window of the
  stream is classified as it completes, and the listen skill returns the
  newest event not yet returned, also one heard while no listen goal ran
  (between two goals, or while the tree drove, looked or turned).

Events that match a trigger rule go out on ``event/audio`` either way.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import OrderedDict
from typing import Literal

import numpy as np
import zenoh
from numpy.typing import NDArray
from pydantic import Field

from interfaces.action import GoalContext, SkillFailure, refused
from interfaces.angles import wrap
from interfaces.backend import Backend
from interfaces.keys import Keys
from interfaces.messages import (
    AudioEvent,
    AudioFrameHeader,
    EmergencyClass,
    ErrorCode,
    ListenGoal,
    ListenResult,
    Pose,
    SchemaError,
    decode,
    decode_audio,
    new_epoch,
)
from interfaces.session import (
    JSON,
    DropCounter,
    RateLimitedLog,
    attachment_bytes,
    payload_bytes,
    safe_handler,
    undeclare,
)
from interfaces.validation import Document, StrictFloat, StrictInt
from perception.audio_in import Windower, WindowSettings
from perception.classifier import SoundClassifier
from perception.triggers import TriggerRules

log = logging.getLogger(__name__)

# Step mode keeps the newest few frames for a listen waiting on its own: bounded by count
# and by bytes whatever the sequence numbers a peer sends.
MAX_BUFFERED_FRAMES = 8
MAX_BUFFERED_BYTES = 32 * 2**20


class DirectionSettings(Document):
    """How the direction of a sound is estimated.

    ``privileged`` uses the simulator's pseudo-truth (the research protocol);
    ``loudest_mic`` is the research's real-robot method; ``gcc_phat`` and
    ``srp_phat`` use the array geometry.
    """

    method: Literal["privileged", "loudest_mic", "gcc_phat", "srp_phat", "none"] = "privileged"
    """privileged (sim pseudo-truth) | loudest_mic | gcc_phat | srp_phat | none."""
    privileged_sigma_deg: StrictFloat = Field(default=15.0, gt=0, le=180)
    """Spread assumed for the pseudo-truth direction (it is exact, doorways are not points)."""
    mic_radius_m: StrictFloat = Field(default=0.05, gt=0, le=2, json_schema_extra={"unit": "m"})
    """Radius of the microphone array."""
    mic_count: StrictInt = Field(default=4, ge=1, le=64)
    """Microphones on the array."""


class AudioPipeline:
    """Classify a window, apply the trigger rules, attach a world-frame direction."""

    def __init__(
        self, classifier: SoundClassifier, rules: TriggerRules, direction: DirectionSettings
    ) -> None:
        self.classifier = classifier
        self.rules = rules
        self.direction = direction
        self.windows = 0
        self._seq = 0
        self.epoch = new_epoch()

    def process(
        self, samples: NDArray[np.float32], header: AudioFrameHeader, t_start: float
    ) -> AudioEvent | None:
        self.windows += 1
        labels = self.classifier.classify(samples, header.rate)
        t_end = t_start + samples.shape[0] / header.rate
        match = self.rules.match(labels, t_end)
        if match is None:
            return None
        eclass, label, score = match
        direction, sigma = self._direction(samples, header)
        self._seq += 1
        return AudioEvent(
            label=label,
            score=float(score),
            emergency_class=EmergencyClass(eclass),
            t=t_end,
            window_start=t_start,
            direction=direction,
            direction_sigma=sigma,
            robot_pose=header.robot_pose,
            labels=[(str(lbl), float(s)) for lbl, s in labels[:5]],
            seq=header.seq,
            # A restart of perception or of the audio source starts a new epoch.
            epoch=f"{self.epoch}-{header.epoch}"[:40],
        )

    def _direction(
        self, samples: NDArray[np.float32], header: AudioFrameHeader
    ) -> tuple[float | None, float | None]:
        method = self.direction.method
        if method == "none":
            return None, None
        if method == "privileged":
            if header.privileged_direction is None:
                return None, None
            return wrap(header.privileged_direction), math.radians(
                self.direction.privileged_sigma_deg
            )
        from perception import doa

        geometry = doa.MicArrayGeometry.circular(
            self.direction.mic_count, self.direction.mic_radius_m
        )
        if samples.shape[1] != geometry.n_mics:
            return None, None
        est = doa.estimate(method, samples, header.rate, geometry)
        if est is None or header.robot_pose is None:
            return None, None
        return wrap(header.robot_pose.yaw + est.angle), est.sigma


class ListenSkill:
    """The listen skill; also the always-on audio event publisher in stream mode."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        pipeline: AudioPipeline,
        backend: Backend | None,
        mode: str = "step",
        window: WindowSettings | None = None,
        frame_timeout_s: float = 3.0,
    ) -> None:
        if mode not in ("step", "stream"):
            raise ValueError(f"listen mode: expected 'step' or 'stream', got {mode!r}")
        if mode == "step" and backend is None:
            raise ValueError("listen mode 'step' needs a backend that can collect audio")
        self.session = session
        self.keys = keys
        self.pipeline = pipeline
        self.backend = backend
        self.mode = mode
        self.frame_timeout_s = frame_timeout_s
        self.dropped = DropCounter()
        self._cond = threading.Condition()
        self._frames: OrderedDict[int, tuple[NDArray[np.float32], AudioFrameHeader]] = OrderedDict()
        self._frame_bytes = 0
        self._log = RateLimitedLog(log)
        self._latest_event: AudioEvent | None = None
        self._event_count = 0
        # Stream mode: _event_count when a listen goal last took an event. A fall is one
        # event (debounce), so one that completes while no goal waits must wait for the next.
        self._taken = 0
        self._windower: Windower | None = None
        self._window_settings = window or WindowSettings()
        self._event_pub = session.declare_publisher(keys.audio_event, encoding=JSON)
        self._sub = session.declare_subscriber(keys.audio, self._on_audio)
        # A microphone's frames carry no robot pose (the sim's do): in stream mode the
        # newest pose on ``state/pose`` turns the array-frame direction into the world frame.
        self._pose: Pose | None = None
        self._pose_sub = (
            session.declare_subscriber(
                keys.pose,
                safe_handler(_decode_pose, self._on_pose, "listen", self.dropped),
            )
            if mode == "stream"
            else None
        )

    def _on_pose(self, pose: Pose) -> None:
        self._pose = pose

    def _on_audio(self, sample: zenoh.Sample) -> None:
        try:
            samples, header = decode_audio(payload_bytes(sample), attachment_bytes(sample))
        except SchemaError as exc:
            self.dropped.add(str(exc))
            self._log.warning("listen: dropped malformed audio frame", str(exc))
            return
        if self.mode == "step":
            with self._cond:
                old = self._frames.pop(header.seq, None)
                if old is not None:
                    self._frame_bytes -= old[0].nbytes
                self._frames[header.seq] = (samples, header)
                self._frame_bytes += samples.nbytes
                # Only the newest few arrivals matter (a listen waits for its own). By
                # arrival, not by seq: a restarted source counts from 0 again, one frame
                # with a huge seq must not push every later one out, and no sequence of
                # seqs can grow the buffer.
                while len(self._frames) > 1 and (
                    len(self._frames) > MAX_BUFFERED_FRAMES
                    or self._frame_bytes > MAX_BUFFERED_BYTES
                ):
                    _, (dropped, _) = self._frames.popitem(last=False)
                    self._frame_bytes -= dropped.nbytes
                self._cond.notify_all()
            return
        self._stream(samples, header)

    def _stream(self, samples: NDArray[np.float32], header: AudioFrameHeader) -> None:
        if header.rate != self._window_settings.rate:
            from perception.audio_in import resample

            samples = resample(samples, header.rate, self._window_settings.rate)
        if self._windower is None or self._windower.channels != samples.shape[1]:
            self._windower = Windower(self._window_settings, samples.shape[1])
        for win in self._windower.push(samples, header.t_start):
            hdr = AudioFrameHeader(
                rate=win.rate,
                channels=samples.shape[1],
                dtype="float32",
                t_start=win.t_start,
                seq=header.seq,
                epoch=header.epoch,
                source=header.source,
                privileged_direction=header.privileged_direction,
                robot_pose=header.robot_pose or self._pose,
            )
            try:
                event = self.pipeline.process(win.samples, hdr, win.t_start)
            except ValueError as exc:
                self.dropped.add(str(exc))
                self._log.warning("listen: window rejected", str(exc))
                continue
            if event is not None:
                self._publish(event)

    def _publish(self, event: AudioEvent) -> None:
        with self._cond:
            self._latest_event = event
            self._event_count += 1
            self._cond.notify_all()
        self._event_pub.put(event.encode())

    def execute(self, goal: ListenGoal, ctx: GoalContext) -> ListenResult:
        ctx.check()
        if self.mode == "stream":
            return self._execute_stream(goal, ctx)
        assert self.backend is not None
        reply = self.backend.step("listen")
        if reply.error:
            raise refused(reply, "listen")
        seq = reply.steps_used
        deadline = time.monotonic() + self.frame_timeout_s
        with self._cond:
            while seq not in self._frames:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise SkillFailure(
                        ErrorCode.BACKEND_ERROR,
                        f"no audio frame {seq} arrived within {self.frame_timeout_s} s",
                    )
                self._cond.wait(left)
            samples, header = self._frames.pop(seq)
            self._frame_bytes -= samples.nbytes
        event = self.pipeline.process(samples, header, header.t_start)
        if event is not None:
            self._publish(event)
        return ListenResult(event=event, pose=header.robot_pose)

    def _execute_stream(self, goal: ListenGoal, ctx: GoalContext) -> ListenResult:
        """The newest event no goal has taken yet: at once when one came since the last
        goal took one, else the first within ``wait_s``."""
        end = time.monotonic() + goal.wait_s
        with self._cond:
            while self._event_count == self._taken and not ctx.cancelled:
                left = end - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(min(0.1, left))
            # A pre-empted goal's result is not read: its event stays for the next goal.
            if ctx.cancelled or self._event_count == self._taken:
                return ListenResult(event=None)
            self._taken = self._event_count
            return ListenResult(event=self._latest_event)

    def close(self) -> None:
        undeclare(*(e for e in (self._sub, self._event_pub, self._pose_sub) if e is not None))


def _decode_pose(sample: zenoh.Sample) -> Pose:
    return decode(Pose, payload_bytes(sample))

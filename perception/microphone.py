"""The robot's microphone as a Zenoh publisher, surviving a device that comes and goes.

A ``sounddevice.InputStream`` runs in callback mode (blocking streams abort Python
on close under JACK, see NOTES). PortAudio calls the callback on its own real-time
thread, so the callback only copies the block into a bounded queue; a worker thread
sanitises it (:func:`perception.audio_in.sanitize`) and publishes it on
``keys.audio`` in the simulator's exact format (``encode_audio`` + an
``AudioFrameHeader`` with ``source="mic"``). Health goes to
``keys.health("microphone")``: ``ok``, ``degraded`` (NaN, clipping, a dead channel,
dropped blocks) or ``deaf`` (no stream, no callbacks, or every channel silent); when
the stream fails or stalls it is closed and reopened with exponential backoff.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal, Protocol

import numpy as np
import pydantic
import zenoh
from numpy.typing import NDArray
from pydantic import Field

from interfaces.keys import Keys
from interfaces.messages import AudioFrameHeader, Health, encode_audio, new_epoch
from interfaces.validation import Document, StrictFloat, StrictInt, StrictStr
from perception.audio_in import AudioCounters, StreamResampler, sanitize

log = logging.getLogger(__name__)

HealthState = Literal["ok", "degraded", "deaf"]


class MicrophoneUnavailable(RuntimeError):
    """The audio stack needed to open a real microphone is missing."""


class MicrophoneSettings(Document):
    """The robot's microphone (config section ``microphone``)."""

    device: StrictStr | StrictInt | None = None
    """PortAudio device name (substring) or index; null: the default input;
    ``wav:FILE`` plays a WAV file as the microphone (drills, tests)."""
    rate: StrictInt = Field(default=16000, ge=1000, le=192000, json_schema_extra={"unit": "Hz"})
    """The rate published."""
    device_rate: StrictInt = Field(default=0, ge=0, le=192000, json_schema_extra={"unit": "Hz"})
    """The rate to open the device at when it cannot deliver ``rate`` itself (many USB
    arrays run only at 48 kHz); 0: open at ``rate``. Resampled seamlessly."""
    channels: StrictInt = Field(default=4, ge=1, le=64)
    """Channels to capture."""
    block_ms: StrictInt = Field(default=64, ge=1, le=1000, json_schema_extra={"unit": "ms"})
    """Block size of the stream."""
    publish_dtype: Literal["float32", "int16"] = "float32"
    """Sample format on ``sensor/audio``."""
    reopen_backoff_s: StrictFloat = Field(default=0.5, gt=0, le=600)
    """Reopen after a failure: the first wait, doubled each failure up to the maximum."""
    reopen_backoff_max_s: StrictFloat = Field(default=10.0, gt=0, le=3600)
    """The longest wait between reopen attempts."""
    stall_timeout_s: StrictFloat = Field(default=1.0, gt=0, le=600)
    """No callback for this long means the device is gone."""
    health_period_s: StrictFloat = Field(default=2.0, gt=0, le=600)
    """Health is published at least this often."""
    degraded_hold_s: StrictFloat = Field(default=2.0, ge=0, le=600)
    """A problem (NaN, dead channel, drops) keeps health "degraded" this long."""
    silent_deaf_s: StrictFloat = Field(default=2.0, gt=0, le=3600)
    """Every channel silent for this long means the microphone hears nothing."""
    clip_level: StrictFloat = Field(default=0.999, gt=0, le=1)
    """Samples at or above this magnitude count as clipped."""
    queue_blocks: StrictInt = Field(default=64, ge=2, le=100_000)
    """Blocks buffered between the audio thread and the publisher."""
    component: StrictStr = Field(default="microphone", pattern=r"^[A-Za-z0-9_-]{1,64}$")
    """Its name in ``health/<component>``."""

    @pydantic.model_validator(mode="after")
    def _consistent(self) -> MicrophoneSettings:
        if self.device_rate and self.device_rate < 1000:
            raise ValueError(f"device_rate: expected 0 or 1000–192000 Hz, got {self.device_rate}")
        if self.reopen_backoff_max_s < self.reopen_backoff_s:
            raise ValueError("reopen_backoff_max_s: expected >= reopen_backoff_s")
        return self

    @property
    def open_rate(self) -> int:
        return self.device_rate or self.rate

    @property
    def blocksize(self) -> int:
        return max(1, int(round(self.open_rate * self.block_ms / 1000)))


class InputStreamLike(Protocol):
    """The part of ``sounddevice.InputStream`` the backend uses."""

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def close(self) -> None: ...


StreamFactory = Callable[..., InputStreamLike]


def sounddevice_factory() -> StreamFactory:
    """``sounddevice.InputStream``, imported only when a real microphone is wanted."""
    try:
        import sounddevice
    except OSError as exc:  # the module imports but cannot load libportaudio
        raise MicrophoneUnavailable(
            f"PortAudio library not found ({exc}): run `apt-get install libportaudio2`"
        ) from exc
    except ImportError as exc:
        raise MicrophoneUnavailable(
            "sounddevice is not installed: `pip install sounddevice` (extra 'audio')"
        ) from exc
    factory: StreamFactory = sounddevice.InputStream
    return factory


@dataclass
class _Block:
    data: NDArray[np.float32]
    t_capture: float  # wall clock when the callback ran (end of the block)
    status: bool  # PortAudio reported an overflow/underflow for this block


class MicrophoneBackend:
    """Capture, sanitise and publish microphone audio; report health; reopen on failure."""

    def __init__(
        self,
        settings: MicrophoneSettings,
        session: zenoh.Session,
        keys: Keys,
        stream_factory: StreamFactory | None = None,
    ) -> None:
        self.settings = settings
        self._factory = stream_factory if stream_factory is not None else sounddevice_factory()
        self._audio_pub = session.declare_publisher(keys.audio)
        self._health_pub = session.declare_publisher(
            keys.health(settings.component), encoding=zenoh.Encoding.APPLICATION_JSON
        )
        self._queue: queue.Queue[_Block] = queue.Queue(maxsize=settings.queue_blocks)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.counters = AudioCounters()
        self._state: HealthState = "deaf"
        self._message = "not started"
        self._last_callback = 0.0
        self._last_problem = -1e9
        self._problem = ""
        self._silent_since: float | None = None
        self._seq = 0
        self._epoch = new_epoch()
        self._next_t: float | None = None  # timestamp of the next published frame
        self._stream: InputStreamLike | None = None
        self._stream_rate = settings.open_rate
        self._resampler: StreamResampler | None = None
        self._dropped_seen = 0

    # --- lifecycle --------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="microphone", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._close_stream()

    def close(self) -> None:
        self.stop()
        self._audio_pub.undeclare()  # type: ignore[no-untyped-call]
        self._health_pub.undeclare()  # type: ignore[no-untyped-call]

    def __enter__(self) -> MicrophoneBackend:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def state(self) -> HealthState:
        return self._state

    def health(self) -> Health:
        with self._lock:
            counters = self.counters.as_dict()
        return Health(
            component=self.settings.component,
            state=self._state,
            t=time.time(),
            message=self._message,
            counters=counters,
        )

    # --- PortAudio thread -------------------------------------------------------

    def _callback(self, indata: NDArray[Any], frames: int, time_info: Any, status: Any) -> None:
        # Real-time thread: copy and hand over, nothing else.
        now = time.time()
        self._last_callback = now
        try:
            self._queue.put_nowait(_Block(np.array(indata, dtype=np.float32), now, bool(status)))
        except queue.Full:
            with self._lock:
                self.counters.bump("dropped_blocks")

    # --- worker -----------------------------------------------------------------

    def _run(self) -> None:
        backoff = self.settings.reopen_backoff_s
        next_health = 0.0
        while not self._stop.is_set():
            if self._stream is None:
                if self._open_stream():
                    backoff = self.settings.reopen_backoff_s
                else:
                    self._publish_health()
                    self._stop.wait(backoff)
                    backoff = min(backoff * 2.0, self.settings.reopen_backoff_max_s)
                    continue
            try:
                block = self._queue.get(timeout=0.05)
            except queue.Empty:
                block = None
            now = time.time()
            if block is not None:
                self._process(block)
            elif now - self._last_callback > self.settings.stall_timeout_s:
                self._fail(f"no audio for {now - self._last_callback:.1f} s: device gone?")
                with self._lock:
                    self.counters.bump("stalls")
                continue
            if self._stream is not None and getattr(self._stream, "active", True) is False:
                self._fail("stream stopped by the audio driver")
                continue
            self._update_state(now)
            if now >= next_health:
                self._publish_health()
                next_health = now + self.settings.health_period_s

    def _open_stream(self) -> bool:
        s = self.settings
        try:
            stream = self._factory(
                samplerate=s.open_rate,
                channels=s.channels,
                dtype="float32",
                blocksize=s.blocksize,
                device=s.device,
                callback=self._callback,
            )
            stream.start()
        # PortAudio raises its own error types (and ValueError for a bad device);
        # whatever the cause, the answer is the same: report deaf and retry later.
        except Exception as exc:
            with self._lock:
                self.counters.bump("open_failures")
            self._set_state("deaf", f"cannot open input device {s.device!r}: {exc}")
            return False
        self._stream = stream
        self._last_callback = time.time()
        self._next_t = None
        self._silent_since = None
        # The driver may grant another rate than the one asked for.
        self._stream_rate = int(getattr(stream, "samplerate", s.open_rate) or s.open_rate)
        self._resampler = (
            StreamResampler(self._stream_rate, s.rate, s.channels)
            if self._stream_rate != s.rate
            else None
        )
        with self._lock:
            self.counters.bump("opens")
        log.info(
            "microphone: opened device %r at %d Hz, %d ch", s.device, self._stream_rate, s.channels
        )
        return True

    def _close_stream(self) -> None:
        stream, self._stream = self._stream, None
        if stream is None:
            return
        for op in (stream.stop, stream.close):
            try:
                op()
            except Exception as exc:  # a vanished device may fail to stop; it is gone anyway
                log.debug("microphone: %s failed: %s", op.__name__, exc)
        while not self._queue.empty():
            self._queue.get_nowait()

    def _fail(self, why: str) -> None:
        log.warning("microphone: %s; reopening", why)
        self._close_stream()
        self._set_state("deaf", why)

    def _process(self, block: _Block) -> None:
        s = self.settings
        rate_in = self._stream_rate
        clean, issues = sanitize(block.data, rate_in, s.channels, rate_in, clip_level=s.clip_level)
        if self._resampler is not None:
            clean = self._resampler.push(clean)
            issues = replace(issues, resampled=True)
        n = clean.shape[0]
        # Timestamps follow the sample count, re-anchored on the wall clock when
        # they drift (first block, after a reopen, or after dropped blocks).
        t_start = block.t_capture - n / s.rate
        if self._next_t is None or abs(self._next_t - t_start) > 0.2:
            self._next_t = t_start
        t_start = self._next_t
        self._next_t = t_start + n / s.rate
        with self._lock:
            self.counters.add(issues, n)
            if block.status:
                self.counters.bump("driver_status_flags")
        problems = []
        if issues.nonfinite:
            problems.append(f"{issues.nonfinite} non-finite samples zeroed")
        if issues.dead_channels and len(issues.dead_channels) < s.channels:
            problems.append(f"dead channel(s) {list(issues.dead_channels)}")
        if issues.channel_mismatch:
            problems.append("device delivered the wrong channel count")
        if issues.clipped > 0.01 * clean.size:
            problems.append("clipping")
        if block.status:
            problems.append("driver overflow")
        if problems:
            self._last_problem = block.t_capture
            self._problem = "; ".join(problems)
        if len(issues.dead_channels) == s.channels:
            if self._silent_since is None:
                self._silent_since = block.t_capture
        else:
            self._silent_since = None

        if n == 0:  # the resampler is still filling its look-ahead
            return
        header = AudioFrameHeader(
            rate=s.rate,
            channels=s.channels,
            dtype=s.publish_dtype,
            t_start=t_start,
            seq=self._seq,
            epoch=self._epoch,
            source="mic",
        )
        self._seq += 1
        payload, attachment = encode_audio(clean, header)
        self._audio_pub.put(payload, attachment=attachment)

    def _update_state(self, now: float) -> None:
        s = self.settings
        with self._lock:
            dropped = self.counters.extra.get("dropped_blocks", 0)
        if dropped != self._dropped_seen:
            self._dropped_seen = dropped
            self._last_problem, self._problem = now, "blocks dropped: worker too slow"
        if self._silent_since is not None and now - self._silent_since >= s.silent_deaf_s:
            self._set_state("deaf", f"all channels silent for {now - self._silent_since:.1f} s")
        elif now - self._last_problem <= s.degraded_hold_s:
            self._set_state("degraded", self._problem)
        else:
            self._set_state("ok", "")

    def _set_state(self, state: HealthState, message: str) -> None:
        changed = state != self._state
        self._state, self._message = state, message
        if changed:
            log.info("microphone: health %s %s", state, message)
            self._publish_health()

    def _publish_health(self) -> None:
        self._health_pub.put(self.health().encode())

"""MicrophoneBackend over a real embedded Zenoh session, fed by a stand-in InputStream."""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import zenoh
from numpy.typing import NDArray

from interfaces.keys import Keys
from interfaces.messages import AudioFrameHeader, Health, decode, decode_audio
from interfaces.session import attachment_bytes, open_session, payload_bytes
from perception.microphone import MicrophoneBackend, MicrophoneSettings

RATE = 16000
CH = 4


class FakeDevice:
    """Plays an array through streams shaped like ``sounddevice.InputStream``.

    ``vanish()`` makes running streams stop calling back and new opens fail, as
    when a USB microphone is unplugged; ``restore()`` plugs it back in.
    """

    def __init__(self, source: NDArray[np.float32]) -> None:
        self.source = source
        self.present = threading.Event()
        self.present.set()
        self.opened = 0

    def vanish(self) -> None:
        self.present.clear()

    def restore(self) -> None:
        self.present.set()

    def open(self, **kwargs: Any) -> FakeStream:
        if not self.present.is_set():
            raise RuntimeError("Error querying device: device unavailable")
        self.opened += 1
        return FakeStream(self, **kwargs)


class FakeStream:
    def __init__(
        self,
        device: FakeDevice,
        *,
        samplerate: float,
        channels: int,
        dtype: str,
        blocksize: int,
        device_id: Any = None,
        callback: Callable[..., None],
        **extra: Any,
    ) -> None:
        assert dtype == "float32"
        self.dev = device
        self.samplerate = samplerate
        self.channels = channels
        self.blocksize = blocksize
        self.callback = callback
        self.active = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._play, daemon=True)

    def _play(self) -> None:
        pos = 0
        src = self.dev.source
        period = self.blocksize / self.samplerate
        next_t = time.monotonic()
        while not self._stop.is_set() and self.dev.present.is_set():
            idx = np.arange(pos, pos + self.blocksize) % src.shape[0]
            self.callback(src[idx, : self.channels], self.blocksize, None, 0)
            pos += self.blocksize
            next_t += period
            # Real-time pacing of the simulated sound card, not test synchronisation.
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def start(self) -> None:
        self.active = True
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        self.stop()

    def __enter__(self) -> FakeStream:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _factory(dev: FakeDevice) -> Callable[..., FakeStream]:
    def make(**kwargs: Any) -> FakeStream:
        kwargs["device_id"] = kwargs.pop("device")
        return dev.open(**kwargs)

    return make


class Collector:
    def __init__(self) -> None:
        self.frames: list[tuple[NDArray[np.float32], AudioFrameHeader]] = []
        self.health: list[Health] = []
        self.lock = threading.Lock()

    def on_audio(self, sample: zenoh.Sample) -> None:
        item = decode_audio(payload_bytes(sample), attachment_bytes(sample))
        with self.lock:
            self.frames.append(item)

    def on_health(self, sample: zenoh.Sample) -> None:
        h = decode(Health, payload_bytes(sample))
        with self.lock:
            self.health.append(h)

    def wait(self, pred: Callable[[], bool], timeout: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if pred():
                    return True
            time.sleep(0.01)  # polling with a deadline
        with self.lock:
            return pred()


@pytest.fixture()
def session() -> Iterator[zenoh.Session]:
    s = open_session()
    yield s
    s.close()  # type: ignore[no-untyped-call]


def _tone(seconds: float = 1.0) -> NDArray[np.float32]:
    t = np.arange(int(RATE * seconds)) / RATE
    return np.stack([0.3 * np.sin(2 * np.pi * (300 + 100 * c) * t) for c in range(CH)], 1).astype(
        np.float32
    )


def _run(
    session: zenoh.Session, dev: FakeDevice, **kw: Any
) -> tuple[MicrophoneBackend, Collector, list[Any]]:
    keys = Keys(robot_id="mictest")
    col = Collector()
    subs = [
        session.declare_subscriber(keys.audio, col.on_audio),
        session.declare_subscriber(keys.health("microphone"), col.on_health),
    ]
    settings = MicrophoneSettings(rate=RATE, channels=CH, block_ms=32, **kw)
    mic = MicrophoneBackend(settings, session, keys, stream_factory=_factory(dev))
    mic.start()
    return mic, col, subs


def test_frames_arrive_decodable_in_the_sim_format(session: zenoh.Session) -> None:
    src = _tone()
    mic, col, _subs = _run(session, FakeDevice(src))
    try:
        assert col.wait(lambda: len(col.frames) >= 10)
        assert col.wait(lambda: any(h.state == "ok" for h in col.health))
    finally:
        mic.close()
    samples, header = col.frames[0]
    assert header.source == "mic"
    assert (header.rate, header.channels, header.dtype) == (RATE, CH, "float32")
    assert header.privileged_direction is None
    assert samples.shape == (512, CH)
    np.testing.assert_allclose(samples, src[:512], atol=1e-6)
    seqs = [h.seq for _, h in col.frames]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    # Timestamps are contiguous: each block starts where the previous ended.
    t = [h.t_start for _, h in col.frames[:10]]
    np.testing.assert_allclose(np.diff(t), 512 / RATE, atol=1e-6)


def test_nan_input_is_zeroed_counted_and_reported_degraded(session: zenoh.Session) -> None:
    src = _tone()
    src[100:200, 1] = np.nan
    src[300, 2] = np.inf
    mic, col, _subs = _run(session, FakeDevice(src), health_period_s=0.1)
    try:
        assert col.wait(lambda: any(h.state == "degraded" for h in col.health))
        assert col.wait(lambda: len(col.frames) >= 5)
        assert col.wait(
            lambda: any(h.counters.get("nonfinite_samples", 0) >= 101 for h in col.health)
        )
    finally:
        mic.close()
    for samples, _ in col.frames:
        assert np.isfinite(samples).all()
    degraded = next(h for h in col.health if h.state == "degraded")
    assert "non-finite" in degraded.message


def test_vanished_device_reports_deaf_then_recovers(session: zenoh.Session) -> None:
    dev = FakeDevice(_tone())
    mic, col, _subs = _run(
        session, dev, stall_timeout_s=0.3, reopen_backoff_s=0.05, reopen_backoff_max_s=0.2
    )
    try:
        assert col.wait(lambda: any(h.state == "ok" for h in col.health))
        dev.vanish()
        assert col.wait(lambda: col.health[-1].state == "deaf")
        with col.lock:
            n_before = len(col.frames)
        dev.restore()
        assert col.wait(lambda: col.health[-1].state == "ok" and len(col.frames) > n_before + 5)
    finally:
        mic.close()
    assert dev.opened >= 2
    last = col.health[-1].counters
    assert last["stalls"] >= 1 and last["opens"] >= 2


def test_missing_channels_are_adapted_and_flagged(session: zenoh.Session) -> None:
    # A device that delivers 2 channels where 4 are configured: frames still have
    # 4 channels (the missing ones silent) and health says what is wrong.
    src = _tone()[:, :2]
    mic, col, _subs = _run(session, FakeDevice(src), health_period_s=0.1)
    try:
        assert col.wait(lambda: any(h.state == "degraded" for h in col.health))
        assert col.wait(lambda: len(col.frames) >= 2)
    finally:
        mic.close()
    samples, header = col.frames[-1]
    assert header.channels == CH and samples.shape[1] == CH
    assert not samples[:, 2:].any()


def test_48k_device_is_resampled_to_16k_without_seams(session: zenoh.Session) -> None:
    # 1 s of a 440 Hz tone (whole cycles, so it loops seamlessly) at 48 kHz.
    t = np.arange(48000) / 48000
    src = np.repeat(0.5 * np.sin(2 * np.pi * 440 * t)[:, None], CH, 1).astype(np.float32)
    mic, col, _subs = _run(session, FakeDevice(src), device_rate=48000)
    try:
        assert col.wait(lambda: sum(f.shape[0] for f, _ in col.frames) >= RATE // 2)
    finally:
        mic.close()
    assert all(h.rate == RATE for _, h in col.frames)
    y = np.concatenate([f for f, _ in col.frames])[:, 0]
    # Compare with an ideal 16 kHz tone at the best-fitting phase: a seam at any
    # block boundary would show up as a large local error.
    n = np.arange(len(y))
    ref_c, ref_s = np.cos(2 * np.pi * 440 * n / RATE), np.sin(2 * np.pi * 440 * n / RATE)
    a, b = np.linalg.lstsq(np.stack([ref_c, ref_s], 1)[100:], y[100:], rcond=None)[0]
    residual = y[100:] - (a * ref_c + b * ref_s)[100:]
    assert np.hypot(a, b) == pytest.approx(0.5, abs=0.01)
    assert np.abs(residual).max() < 0.01
    assert col.health[-1].counters["resampled_blocks"] >= 1


@pytest.mark.slow
def test_jack_dummy_smoke(session: zenoh.Session) -> None:
    """Real PortAudio callback stream against a JACK dummy server (silent but paced)."""
    if shutil.which("jackd") is None:
        pytest.skip("jackd not installed (apt-get install -y jackd2 libportaudio2)")
    try:
        import sounddevice  # noqa: F401
    except OSError:
        pytest.skip("PortAudio library missing (apt-get install -y libportaudio2)")
    name = f"hetest{time.monotonic_ns() % 100000}"
    env = {"JACK_DEFAULT_SERVER": name, "JACK_NO_AUDIO_RESERVATION": "1"}
    import os

    env = {**os.environ, **env}
    proc = subprocess.Popen(
        [
            "jackd",
            "--no-realtime",
            "-n",
            name,
            "-d",
            "dummy",
            "-r",
            "16000",
            "-p",
            "512",
            "-C",
            "4",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        os.environ["JACK_DEFAULT_SERVER"] = name
        import sounddevice as sd

        sd._terminate()
        sd._initialize()
        deadline = time.monotonic() + 5
        jack = None
        while time.monotonic() < deadline and jack is None:
            for i, d in enumerate(sd.query_devices()):
                if d["max_input_channels"] >= 4:
                    jack = i
            if jack is None:
                sd._terminate()
                time.sleep(0.2)  # waiting for jackd to come up (poll with deadline)
                sd._initialize()
        if jack is None:
            pytest.skip("JACK dummy server did not expose an input device")
        keys = Keys(robot_id="jacktest")
        col = Collector()
        _sub = session.declare_subscriber(keys.audio, col.on_audio)
        settings = MicrophoneSettings(device=jack, rate=RATE, channels=CH, block_ms=32)
        with MicrophoneBackend(settings, session, keys):
            assert col.wait(lambda: len(col.frames) >= 5, timeout=10)
        assert col.frames[0][1].channels == CH
    finally:
        os.environ.pop("JACK_DEFAULT_SERVER", None)
        # Shut PortAudio down while jackd still runs: terminating it afterwards
        # (sounddevice's atexit) trips an assertion in PortAudio's JACK host API.
        if "sounddevice" in sys.modules:
            sys.modules["sounddevice"]._terminate()
        proc.terminate()
        proc.wait(timeout=5)

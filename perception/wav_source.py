"""A WAV file played as if it were the microphone: drills, demos and tests on a robot.

Configure ``microphone.device: "wav:/path/to/file.wav"``. :class:`WavInputStream`
has the shape of ``sounddevice.InputStream`` in callback mode: a thread calls the
callback with ``blocksize`` frames at the real rate, so the whole microphone
code path (queue, sanitising, resampling, health, publishing) runs as with a
device. The file is played once, then a quiet noise floor (about -60 dBFS, as a
real room) continues; a file that does not exist yet fails to open like an
unplugged device, so the microphone reports ``deaf`` and retries until it appears.
"""

from __future__ import annotations

import threading
import time
import wave
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

PREFIX = "wav:"


def read_wav(path: str | Path) -> tuple[NDArray[np.float32], int]:
    """(samples in [-1, 1] of shape (frames, channels), rate) of a 16-bit PCM WAV file."""
    with wave.open(str(path), "rb") as w:
        if w.getsampwidth() != 2:
            raise ValueError(f"{path}: expected 16-bit PCM, got {8 * w.getsampwidth()}-bit")
        rate, channels = w.getframerate(), w.getnchannels()
        raw = w.readframes(w.getnframes())
    data = np.frombuffer(raw, dtype="<i2").astype(np.float32) / 32768.0
    return data.reshape(-1, channels), rate


def write_wav(path: str | Path, samples: NDArray[np.floating[Any]], rate: int) -> None:
    arr = np.asarray(samples, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    pcm = np.clip(np.round(arr * 32767.0), -32768, 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(arr.shape[1])
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(pcm.tobytes())


class WavInputStream:
    """``sounddevice.InputStream``-shaped playback of a WAV file in real time."""

    def __init__(
        self,
        *,
        samplerate: int,
        channels: int,
        blocksize: int,
        callback: Callable[[NDArray[np.float32], int, Any, Any], None],
        device: str | int | None = None,
        dtype: str = "float32",
    ) -> None:
        path = str(device or "")[len(PREFIX) :]
        try:
            data, rate = read_wav(path)
        except (OSError, EOFError, wave.Error) as exc:
            raise OSError(f"cannot open {path}: {exc}") from exc
        if rate != samplerate:
            raise ValueError(f"{path}: {rate} Hz, the stream was opened at {samplerate} Hz")
        if data.shape[1] != channels:
            # A mono recording feeds every channel (no direction from it, but it is heard).
            data = np.repeat(data[:, :1], channels, axis=1)
        self.samplerate = samplerate
        self._data = data
        self._block = blocksize
        self._callback = callback
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rng = np.random.default_rng(0)
        self.active = False

    def start(self) -> None:
        self.active = True
        self._thread = threading.Thread(target=self._run, name="wav-input", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        n, pos = self._block, 0
        period = n / self.samplerate
        next_t = time.monotonic()
        while not self._stop.is_set():
            block = self._data[pos : pos + n]
            pos += n
            if block.shape[0] < n:
                noise = self._rng.normal(0.0, 1e-3, (n - block.shape[0], self._data.shape[1]))
                block = np.concatenate([block, noise.astype(np.float32)])
            self._callback(block, n, None, None)
            next_t += period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.active = False

    def close(self) -> None:
        self.stop()

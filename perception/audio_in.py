"""Audio input conditioning: sanitising raw blocks, resampling, and overlapping windows.

A microphone (or the simulator) delivers small blocks of multichannel PCM. Before
anything classifies them, :func:`sanitize` makes every block safe to use (finite,
in range, the configured rate and channel count) and says what it had to fix, so a
health monitor can tell a flaky microphone from a healthy one. :class:`Windower`
then cuts the stream into the overlapping windows the classifier and the direction
estimator read (4 s long, hop at most 1 s, as in the research).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.signal import resample_poly

FloatArray = NDArray[np.float32]


@dataclass(frozen=True)
class WindowSettings:
    """How the stream is cut into analysis windows."""

    window_s: float = 4.0
    hop_s: float = 1.0
    rate: int = 16000
    # A jump in block timestamps larger than this starts a fresh window (no window
    # spans a gap, e.g. after the microphone was reopened).
    max_gap_s: float = 0.25

    def __post_init__(self) -> None:
        if not 1000 <= self.rate <= 192000:
            raise ValueError(f"rate: expected 1000–192000 Hz, got {self.rate}")
        if not 0.1 <= self.window_s <= 60.0:
            raise ValueError(f"window_s: expected 0.1–60 s, got {self.window_s}")
        if not 0.0 < self.hop_s <= min(1.0, self.window_s):
            raise ValueError(f"hop_s: expected 0 < hop_s <= min(1 s, window_s), got {self.hop_s}")
        if self.max_gap_s <= 0.0:
            raise ValueError(f"max_gap_s: expected > 0, got {self.max_gap_s}")

    @property
    def window_frames(self) -> int:
        return int(round(self.window_s * self.rate))

    @property
    def hop_frames(self) -> int:
        return max(1, int(round(self.hop_s * self.rate)))


@dataclass(frozen=True)
class Window:
    """One analysis window: ``samples`` has shape (frames, channels)."""

    samples: FloatArray
    t_start: float
    rate: int

    @property
    def duration(self) -> float:
        return float(self.samples.shape[0]) / self.rate


class Windower:
    """A ring buffer that turns pushed blocks into overlapping fixed-length windows.

    Not thread-safe: one producer pushes (the microphone worker or a listener).
    """

    def __init__(self, settings: WindowSettings, channels: int) -> None:
        if channels < 1:
            raise ValueError(f"channels: expected >= 1, got {channels}")
        self.settings = settings
        self.channels = channels
        self._ring = np.zeros((settings.window_frames, channels), dtype=np.float32)
        self._write = 0  # next ring index to write
        self._total = 0  # frames written since the last reset
        self._since_emit = 0  # frames written since the last window (or reset)
        self._t0: float | None = None  # time of the first frame since the last reset
        self.gaps = 0  # discontinuities seen (each restarts the window)

    def reset(self) -> None:
        self._write = 0
        self._total = 0
        self._since_emit = 0
        self._t0 = None

    def push(self, frames: NDArray[Any], t_start: float) -> list[Window]:
        """Add a block (frames, channels) whose first frame was captured at ``t_start``.

        Returns the windows completed by this block, oldest first (several when a
        block spans more than one hop).
        """
        block = np.asarray(frames, dtype=np.float32)
        if block.ndim == 1:
            block = block[:, None]
        if block.ndim != 2 or block.shape[1] != self.channels:
            raise ValueError(
                f"frames: expected shape (n, {self.channels}), got {tuple(np.shape(frames))}"
            )
        if not math.isfinite(t_start):
            raise ValueError(f"t_start: expected a finite time, got {t_start}")
        rate = self.settings.rate
        if self._t0 is not None:
            expected = self._t0 + self._total / rate
            if abs(t_start - expected) > self.settings.max_gap_s:
                self.gaps += 1
                self.reset()
        if self._t0 is None:
            self._t0 = t_start
        out: list[Window] = []
        hop = self.settings.hop_frames
        pos = 0
        n_win = self._ring.shape[0]
        while pos < block.shape[0]:
            # Write up to the next window boundary at most, so no window is skipped.
            need = n_win - self._total if self._total < n_win else hop - self._since_emit
            n = min(block.shape[0] - pos, max(1, need))
            self._write_chunk(block[pos : pos + n])
            pos += n
            if self._total >= n_win and self._since_emit >= hop:
                out.append(self._snapshot())
                self._since_emit = 0
        return out

    def _write_chunk(self, chunk: FloatArray) -> None:
        size = self._ring.shape[0]
        n = chunk.shape[0]
        first = min(n, size - self._write)
        self._ring[self._write : self._write + first] = chunk[:first]
        if n > first:
            self._ring[: n - first] = chunk[first:]
        self._write = (self._write + n) % size
        self._total += n
        self._since_emit += n

    def _snapshot(self) -> Window:
        samples = np.concatenate([self._ring[self._write :], self._ring[: self._write]])
        assert self._t0 is not None
        t = self._t0 + (self._total - self._ring.shape[0]) / self.settings.rate
        return Window(samples=samples, t_start=t, rate=self.settings.rate)


def resample(x: NDArray[Any], from_rate: int, to_rate: int) -> FloatArray:
    """Polyphase resampling along axis 0 (frames); float32 out."""
    if from_rate <= 0 or to_rate <= 0:
        raise ValueError(f"rates must be positive, got {from_rate} -> {to_rate}")
    arr = np.asarray(x, dtype=np.float32)
    if from_rate == to_rate:
        return arr
    g = math.gcd(int(from_rate), int(to_rate))
    out = resample_poly(arr, int(to_rate) // g, int(from_rate) // g, axis=0)
    return np.asarray(out, dtype=np.float32)


class StreamResampler:
    """Polyphase resampling of a block stream with no seams at block boundaries.

    Resampling each block on its own (as :func:`resample` does) zero-pads its
    edges: every block boundary becomes a click, which an impact detector would
    hear as a thud. Here each chunk is resampled with real input on both sides
    (the previous samples, and a short look-ahead held back until the next block),
    and only the outputs those surround are kept. Latency: the look-ahead, about
    ten input samples per unit of the larger rate ratio term (under 20 ms).
    """

    def __init__(self, from_rate: int, to_rate: int, channels: int) -> None:
        if from_rate <= 0 or to_rate <= 0:
            raise ValueError(f"rates must be positive, got {from_rate} -> {to_rate}")
        g = math.gcd(int(from_rate), int(to_rate))
        self.up, self.down = int(to_rate) // g, int(from_rate) // g
        # resample_poly's filter reaches 10 * max(up, down) taps each side at the
        # upsampled rate; the context is that many input samples, rounded up to
        # whole multiples of ``down`` so output samples stay on one grid.
        reach = math.ceil(10 * max(self.up, self.down) / self.up) + 1
        self.pad = math.ceil(reach / self.down) * self.down
        self.channels = channels
        self._hist = np.zeros((self.pad, channels), np.float32)
        self._pending = np.zeros((0, channels), np.float32)

    def push(self, block: NDArray[Any]) -> FloatArray:
        x = np.asarray(block, dtype=np.float32).reshape(-1, self.channels)
        if self.up == self.down:
            return x
        self._pending = np.concatenate([self._pending, x])
        n = (self._pending.shape[0] - self.pad) // self.down * self.down
        if n <= 0:
            return np.zeros((0, self.channels), np.float32)
        ext = np.concatenate([self._hist, self._pending[: n + self.pad]])
        y = resample_poly(ext, self.up, self.down, axis=0)
        lo = self.pad * self.up // self.down
        out = np.asarray(y[lo : lo + n * self.up // self.down], dtype=np.float32)
        self._hist = ext[n : n + self.pad].copy()
        self._pending = self._pending[n:]
        return out


@dataclass(frozen=True)
class AudioIssues:
    """What :func:`sanitize` found and fixed in one block."""

    nonfinite: int = 0  # NaN/inf samples, replaced by 0
    clipped: int = 0  # samples at or beyond the clip level
    dead_channels: tuple[int, ...] = ()  # channels that were constant over the block
    resampled: bool = False
    channel_mismatch: bool = False  # the block had the wrong channel count (adapted)

    @property
    def clean(self) -> bool:
        return not (
            self.nonfinite
            or self.clipped
            or self.dead_channels
            or self.resampled
            or self.channel_mismatch
        )


@dataclass
class AudioCounters:
    """Running totals of :class:`AudioIssues`, as ``Health.counters`` wants them."""

    blocks: int = 0
    frames: int = 0
    nonfinite_samples: int = 0
    clipped_samples: int = 0
    dead_channel_blocks: int = 0
    resampled_blocks: int = 0
    channel_mismatch_blocks: int = 0
    extra: dict[str, int] = field(default_factory=dict)

    def add(self, issues: AudioIssues, frames: int) -> None:
        self.blocks += 1
        self.frames += frames
        self.nonfinite_samples += issues.nonfinite
        self.clipped_samples += issues.clipped
        self.dead_channel_blocks += int(bool(issues.dead_channels))
        self.resampled_blocks += int(issues.resampled)
        self.channel_mismatch_blocks += int(issues.channel_mismatch)

    def bump(self, name: str, n: int = 1) -> None:
        self.extra[name] = self.extra.get(name, 0) + n

    def as_dict(self) -> dict[str, int]:
        out = {
            "blocks": self.blocks,
            "frames": self.frames,
            "nonfinite_samples": self.nonfinite_samples,
            "clipped_samples": self.clipped_samples,
            "dead_channel_blocks": self.dead_channel_blocks,
            "resampled_blocks": self.resampled_blocks,
            "channel_mismatch_blocks": self.channel_mismatch_blocks,
        }
        out.update(self.extra)
        return out


def sanitize(
    frames: NDArray[Any],
    expected_rate: int,
    expected_channels: int,
    rate: int,
    *,
    clip_level: float = 0.999,
    dead_eps: float = 1e-7,
    channel_policy: Literal["adapt", "error"] = "adapt",
) -> tuple[FloatArray, AudioIssues]:
    """Make a raw block safe: float32 (frames, expected_channels) at ``expected_rate``.

    ``rate`` is the rate the block was really captured at. Non-finite samples are
    zeroed and counted; samples at or beyond ``clip_level`` are counted (and limited
    to [-1, 1]); a channel whose peak-to-peak is at most ``dead_eps`` is reported
    dead; a wrong rate is resampled. A wrong channel count raises ``ValueError``
    with ``channel_policy="error"``; with ``"adapt"`` extra channels are dropped and
    missing ones are filled with silence (and so reported dead).
    Integer PCM (int16/int32) is scaled to [-1, 1].
    """
    arr = np.asarray(frames)
    if arr.dtype.kind in "iu":
        info = np.iinfo(arr.dtype)
        arr = arr.astype(np.float32) / float(max(abs(info.min), info.max))
    elif arr.dtype.kind != "f":
        raise ValueError(f"frames: expected a numeric array, got dtype {arr.dtype}")
    arr = np.array(arr, dtype=np.float32, copy=True)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"frames: expected shape (frames, channels), got {arr.shape}")

    mismatch = arr.shape[1] != expected_channels
    if mismatch:
        if channel_policy == "error":
            raise ValueError(f"frames: expected {expected_channels} channels, got {arr.shape[1]}")
        if arr.shape[1] > expected_channels:
            arr = arr[:, :expected_channels]
        else:
            pad = np.zeros((arr.shape[0], expected_channels - arr.shape[1]), np.float32)
            arr = np.concatenate([arr, pad], axis=1)

    bad = ~np.isfinite(arr)
    nonfinite = int(bad.sum())
    if nonfinite:
        arr[bad] = 0.0

    clipped = int((np.abs(arr) >= clip_level).sum())
    if clipped:
        np.clip(arr, -1.0, 1.0, out=arr)

    resampled = rate != expected_rate
    if resampled:
        arr = resample(arr, rate, expected_rate)

    if arr.shape[0]:
        span = arr.max(axis=0) - arr.min(axis=0)
        dead = tuple(int(i) for i in np.flatnonzero(span <= dead_eps))
    else:
        dead = ()
    return arr, AudioIssues(nonfinite, clipped, dead, resampled, mismatch)

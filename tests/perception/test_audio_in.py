"""Sanitising, resampling and windowing of raw audio blocks."""

from __future__ import annotations

import numpy as np
import pytest

from perception.audio_in import (
    AudioCounters,
    StreamResampler,
    Windower,
    WindowSettings,
    resample,
    sanitize,
)

RATE = 16000


def _stream(seconds: float, ch: int = 2) -> np.ndarray:
    # Each sample holds its own index, so windows can be checked exactly.
    n = int(seconds * RATE)
    idx = np.arange(n, dtype=np.float32)[:, None] / n
    return np.repeat(idx, ch, axis=1)


def test_windows_are_4s_long_and_hop_as_configured() -> None:
    w = Windower(WindowSettings(window_s=4.0, hop_s=0.5, rate=RATE), channels=2)
    data = _stream(6.0)
    windows = []
    block = 512
    for i in range(0, data.shape[0], block):
        windows += w.push(data[i : i + block], t_start=100.0 + i / RATE)
    # 4 s then one every 0.5 s up to 6 s: starts at 0, 0.5, ..., 2.0.
    assert [round(x.t_start - 100.0, 6) for x in windows] == [0.0, 0.5, 1.0, 1.5, 2.0]
    for win in windows:
        assert win.samples.shape == (4 * RATE, 2)
        start = int(round((win.t_start - 100.0) * RATE))
        np.testing.assert_array_equal(win.samples, data[start : start + 4 * RATE])


def test_one_big_block_yields_every_window_it_completes() -> None:
    w = Windower(WindowSettings(window_s=1.0, hop_s=0.25, rate=RATE), channels=1)
    windows = w.push(_stream(2.0, ch=1), t_start=0.0)
    assert [x.t_start for x in windows] == [0.0, 0.25, 0.5, 0.75, 1.0]


def test_a_time_gap_restarts_the_window() -> None:
    w = Windower(WindowSettings(window_s=1.0, hop_s=0.5, rate=RATE), channels=1)
    assert len(w.push(np.zeros((RATE // 2, 1)), t_start=0.0)) == 0
    # The device was reopened: the next block starts 3 s later.
    out = w.push(np.ones((RATE, 1)), t_start=3.5)
    assert w.gaps == 1
    assert len(out) == 1 and out[0].t_start == 3.5 and out[0].samples.min() == 1.0


def test_window_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="hop_s"):
        WindowSettings(hop_s=1.5)
    with pytest.raises(ValueError, match="rate"):
        WindowSettings(rate=10)
    with pytest.raises(ValueError, match="frames"):
        Windower(WindowSettings(), channels=2).push(np.zeros((10, 3)), 0.0)


def test_resample_keeps_a_tone_at_its_frequency() -> None:
    t = np.arange(48000) / 48000
    x = np.sin(2 * np.pi * 1000 * t)[:, None]
    y = resample(x, 48000, RATE)
    assert y.shape == (RATE, 1) and y.dtype == np.float32
    spectrum = np.abs(np.fft.rfft(y[:, 0]))
    assert abs(int(np.argmax(spectrum)) - 1000) <= 1  # 1 Hz bins over 1 s


def test_nan_and_inf_are_zeroed_and_counted() -> None:
    x = np.full((100, 2), 0.1, np.float32)
    x[3, 0] = np.nan
    x[5, 1] = np.inf
    x[7, 1] = -np.inf
    clean, issues = sanitize(x, RATE, 2, RATE)
    assert np.isfinite(clean).all()
    assert issues.nonfinite == 3
    assert clean[3, 0] == 0.0 and clean[0, 0] == pytest.approx(0.1)


def test_clipping_is_counted_and_limited() -> None:
    x = np.zeros((100, 1), np.float32)
    x[::10, 0] = 1.5
    x[1, 0] = 0.3
    clean, issues = sanitize(x, RATE, 1, RATE)
    assert issues.clipped == 10
    assert clean.max() == 1.0


def test_dead_constant_channel_is_flagged() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(0, 0.1, (400, 3)).astype(np.float32)
    x[:, 1] = 0.25  # stuck at a DC level
    _, issues = sanitize(x, RATE, 3, RATE)
    assert issues.dead_channels == (1,)


def test_wrong_rate_is_resampled() -> None:
    x = np.zeros((4800, 2), np.float32) + 0.01 * np.arange(4800)[:, None] / 4800
    clean, issues = sanitize(x, RATE, 2, 48000)
    assert issues.resampled and clean.shape == (1600, 2)


def test_wrong_channel_count_is_adapted_or_refused() -> None:
    x = np.random.default_rng(1).normal(0, 0.1, (200, 6)).astype(np.float32)
    clean, issues = sanitize(x, RATE, 4, RATE)
    assert issues.channel_mismatch and clean.shape == (200, 4)
    np.testing.assert_array_equal(clean, x[:, :4])
    mono = x[:, :1]
    clean, issues = sanitize(mono, RATE, 2, RATE)
    assert clean.shape == (200, 2) and issues.dead_channels == (1,)
    with pytest.raises(ValueError, match="expected 4 channels, got 6"):
        sanitize(x, RATE, 4, RATE, channel_policy="error")


def test_int16_is_scaled() -> None:
    x = np.array([[16384], [-32768]], np.int16)
    clean, _ = sanitize(x, RATE, 1, RATE)
    assert clean[0, 0] == pytest.approx(0.5) and clean[1, 0] == pytest.approx(-1.0)


def test_counters_accumulate_for_health() -> None:
    c = AudioCounters()
    x = np.full((10, 1), np.nan, np.float32)
    for _ in range(3):
        _, issues = sanitize(x, RATE, 1, RATE)
        c.add(issues, 10)
    c.bump("stalls")
    d = c.as_dict()
    assert d["blocks"] == 3 and d["nonfinite_samples"] == 30 and d["stalls"] == 1
    assert d["dead_channel_blocks"] == 3
    assert all(isinstance(v, int) for v in d.values())


@pytest.mark.parametrize(("src", "dst"), [(48000, 16000), (44100, 16000), (8000, 16000)])
def test_stream_resampler_has_no_seams_at_block_boundaries(src: int, dst: int) -> None:
    t = np.arange(src * 2) / src
    x = np.sin(2 * np.pi * 440 * t)[:, None].astype(np.float32)
    r = StreamResampler(src, dst, channels=1)
    rng = np.random.default_rng(0)
    out, i = [], 0
    while i < x.shape[0]:
        n = int(rng.integers(100, 2000))  # uneven blocks, as a driver may deliver
        out.append(r.push(x[i : i + n]))
        i += n
    y = np.concatenate(out)[:, 0]
    assert dst * 2 - y.shape[0] <= r.pad * r.up // r.down + r.up  # only the look-ahead is held
    ideal = np.sin(2 * np.pi * 440 * np.arange(y.shape[0]) / dst)
    assert np.abs(y - ideal)[200:].max() < 0.005
    # Resampling each block on its own instead leaves clicks at the seams.
    seamed = np.concatenate([resample(x[j : j + 1000], src, dst) for j in range(0, src, 1000)])
    ideal_s = np.sin(2 * np.pi * 440 * np.arange(seamed.shape[0]) / dst)
    assert np.abs(seamed[:, 0] - ideal_s)[200:].max() > 0.02

"""Synthetic sounds and rooms for training and evaluating the learned sound model.

- alarms: ISO 8201 temporal-three (smoke) and temporal-four (CO) patterns from a
  piezo horn (2.8-3.6 kHz, random harmonics) or a 520 Hz square-wave sounder, with
  the timing tolerances real sounders have;
- impacts and breaking glass: modal synthesis (a body, a chair, a box on a floor;
  shards with ringing partials), on top of the simulator's own renderings;
- voices: ``espeak-ng`` sentences, shouted phrases and calls for help;
- rooms: pyroomacoustics image-source early reflections of a random shoebox room
  plus a diffuse tail that decays at the requested RT60 (the image-source method
  alone costs seconds per response past RT60 0.6 s).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from sim_backend.sound_sources import render_source

RATE = 16000
F32 = NDArray[np.float32]

T3 = [(0.0, 0.5), (1.0, 1.5), (2.0, 2.5)]
T3_PERIOD = 4.0
T4 = [(0.0, 0.1), (0.2, 0.3), (0.4, 0.5), (0.6, 0.7)]
T4_PERIOD = 5.7


def _norm(x: NDArray[np.float64], peak: float = 0.7) -> F32:
    m = float(np.max(np.abs(x))) if x.size else 0.0
    out: F32 = (x * (peak / m if m > 0 else 1.0)).astype(np.float32)
    return out


def alarm(kind: str, rng: np.random.Generator, seconds: float = 4.0) -> tuple[F32, bool]:
    """A T3 ("smoke") or T4 ("co") alarm window; also whether any pulse is in it."""
    n = int(seconds * RATE)
    t = np.arange(n) / RATE
    square = rng.random() < 0.2
    if square:
        f = rng.uniform(500, 540)
        tone = sum(np.sin(2 * np.pi * k * f * t) / k for k in range(1, 16, 2))
    else:
        f = rng.uniform(2800, 3600)
        # A piezo horn warbles a little.
        ph = 2 * np.pi * f * t + rng.uniform(0, 0.3) * np.sin(2 * np.pi * rng.uniform(2, 8) * t)
        tone = np.sin(ph)
        for k in (2, 3):
            if k * f < RATE / 2:
                tone = tone + rng.uniform(0, 0.4) * np.sin(k * ph)
    pattern, period = (T3, T3_PERIOD) if kind == "smoke" else (T4, T4_PERIOD)
    stretch = rng.uniform(0.9, 1.1)  # the standard allows +-10 %
    on_scale = rng.uniform(0.85, 1.15)
    # Start anywhere in the cycle, but with the window holding some of the pattern.
    offset = rng.uniform(-period * stretch + 0.6, 0.3)
    gate = np.zeros(n)
    cyc = offset
    while cyc < seconds:
        for a, b in pattern:
            s = cyc + a * stretch
            e = s + (b - a) * on_scale
            i0, i1 = int(max(0.0, s) * RATE), int(max(0.0, min(seconds, e)) * RATE)
            if i1 > i0:
                gate[i0:i1] = 1.0
        cyc += period * stretch
    ramp = np.hanning(2 * int(0.003 * RATE) + 1)
    gate = np.convolve(gate, ramp / ramp.sum(), mode="same")
    return _norm(tone * gate), bool(gate.max() > 0.5)


def _modes(
    freqs: list[float], decays: list[float], amps: list[float], n: int
) -> NDArray[np.float64]:
    t = np.arange(n) / RATE
    out = np.zeros(n)
    for f, d, a in zip(freqs, decays, amps, strict=True):
        out += a * np.sin(2 * np.pi * f * t) * np.exp(-t / d)
    return out


def _noise_burst(
    rng: np.random.Generator, n: int, lo: float, hi: float, decay: float
) -> NDArray[np.float64]:
    x = rng.standard_normal(n)
    sos = signal.butter(
        2, [max(lo, 20.0), min(hi, RATE / 2 - 100)], "bandpass", fs=RATE, output="sos"
    )
    t = np.arange(n) / RATE
    out: NDArray[np.float64] = signal.sosfilt(sos, x) * np.exp(-t / decay)
    return out


def impact(rng: np.random.Generator) -> F32:
    """A body, a chair or a heavy object hitting the floor (0.3-1.2 s)."""
    r = rng.random()
    if r < 0.35:
        kind = str(rng.choice(["person_fall", "box_fall", "suitcase_fall"]))
        return render_source(kind, RATE, rng)
    n = int(rng.uniform(0.4, 1.2) * RATE)
    out = np.zeros(n)
    heavy = rng.random() < 0.6
    k = int(rng.integers(1, 4))
    freqs = list(rng.uniform(40, 160 if heavy else 400, k))
    decays = list(rng.uniform(0.03, 0.18, k))
    amps = list(rng.uniform(0.3, 1.0, k))
    body = _modes(freqs, decays, amps, n)
    body += rng.uniform(0.2, 1.0) * _noise_burst(
        rng, n, rng.uniform(30, 100), rng.uniform(400, 4000), rng.uniform(0.01, 0.06)
    )
    out += body
    # Bounces and limbs: smaller copies a little later.
    for _ in range(int(rng.integers(0, 3))):
        d = int(rng.uniform(0.05, 0.35) * RATE)
        g = rng.uniform(0.1, 0.5)
        out[d:] += g * body[: n - d]
    # A scuff or rattle.
    if rng.random() < 0.5:
        out += rng.uniform(0.01, 0.08) * _noise_burst(rng, n, 300, 3000, 0.15)
    return _norm(out, rng.uniform(0.5, 0.9))


def glass(rng: np.random.Generator) -> F32:
    """Breaking glass: a crack, then shards ringing at high partials (0.5-1.5 s)."""
    n = int(rng.uniform(0.5, 1.5) * RATE)
    out = 0.8 * _noise_burst(rng, n, 1500, 7500, rng.uniform(0.005, 0.02))
    out += 0.3 * _noise_burst(rng, n, 100, 1000, 0.02)
    for _ in range(int(rng.integers(8, 30))):
        s = int(min(rng.exponential(0.15), 0.8) * n)
        m = n - s
        k = int(rng.integers(1, 4))
        shard = _modes(
            list(rng.uniform(2000, 7800, k)),
            list(rng.uniform(0.01, 0.12, k)),
            list(rng.uniform(0.05, 0.4, k)),
            m,
        )
        shard += 0.2 * _noise_burst(rng, m, 2000, 7800, 0.005)
        out[s:] += shard
    return _norm(out, rng.uniform(0.5, 0.9))


def rendered(kind: str, rng: np.random.Generator) -> F32:
    return render_source(kind, RATE, rng)


def espeak(text: str, voice: str, pitch: int, speed: int, amplitude: int = 100) -> F32 | None:
    """``espeak-ng`` speech at 16 kHz, or None where it is not installed."""
    exe = shutil.which("espeak-ng")
    if exe is None:
        return None
    with tempfile.TemporaryDirectory() as d:
        wav = Path(d) / "s.wav"
        subprocess.run(
            [
                exe,
                "-v",
                voice,
                "-p",
                str(pitch),
                "-s",
                str(speed),
                "-a",
                str(amplitude),
                "-w",
                str(wav),
                text,
            ],
            check=True,
            capture_output=True,
        )
        import soundfile as sf

        x, rate = sf.read(str(wav), dtype="float64", always_2d=True)
    mono = x.mean(axis=1)
    if rate != RATE:
        g = int(np.gcd(int(rate), RATE))
        mono = signal.resample_poly(mono, RATE // g, int(rate) // g)
    return _norm(mono, 0.7)


VOICES = ("en", "en+f3", "en+m3", "en+f2", "en-us", "en+f4", "en+m7", "de", "fr", "es")


def room_response(rng: np.random.Generator, rt60: float) -> F32:
    """A room impulse response with the given RT60 (s), normalised to unit direct path."""
    import pyroomacoustics as pra

    dims = [rng.uniform(3, 8), rng.uniform(2.5, 6), rng.uniform(2.4, 3.2)]
    try:
        e_abs, _ = pra.inverse_sabine(rt60, dims)
    except ValueError:
        e_abs = 0.99
    room = pra.ShoeBox(dims, fs=RATE, materials=pra.Material(float(e_abs)), max_order=6)
    src = [rng.uniform(0.3, d - 0.3) for d in dims]
    mic = [rng.uniform(0.3, d - 0.3) for d in dims]
    room.add_source(src)
    room.add_microphone(np.array(mic)[:, None])
    room.compute_rir()
    early = np.asarray(room.rir[0][0], dtype=np.float64)
    direct = int(np.argmax(np.abs(early)))
    # Diffuse tail from the end of the early part on, decaying 60 dB in rt60 and
    # faster at high frequencies (air and soft furnishing absorb them).
    n = int((rt60 * 1.2 + 0.05) * RATE) + direct
    h = np.zeros(max(n, early.size))
    h[: early.size] = early
    t = np.arange(h.size) / RATE
    lo = signal.sosfilt(signal.butter(2, 2000, fs=RATE, output="sos"), rng.standard_normal(h.size))
    hi = rng.standard_normal(h.size) - lo
    tail = lo * np.exp(-6.9 * t / rt60) + hi * np.exp(-6.9 * t / (0.6 * rt60))
    start = direct + int(0.02 * RATE)
    tail[:start] = 0.0
    early_energy = float(np.sum(early[direct + 1 :] ** 2)) + 1e-12
    level = np.sqrt(early_energy / (np.sum(tail[start : start + int(0.05 * RATE)] ** 2) + 1e-12))
    h += tail * level * 0.3
    h /= np.abs(h[direct]) + 1e-12
    return h.astype(np.float32)


def reverberate(x: F32, h: F32) -> F32:
    y = signal.fftconvolve(x.astype(np.float64), h.astype(np.float64))[: x.size]
    out: F32 = y.astype(np.float32)
    return out


def band_limit(x: F32, rng: np.random.Generator) -> F32:
    """A robot's microphones: a high-pass at 60-300 Hz and a low-pass at 3.5-7.5 kHz."""
    hp = rng.uniform(60, 300)
    lp = rng.uniform(3500, 7500)
    sos = signal.butter(2, [hp, lp], "bandpass", fs=RATE, output="sos")
    out: F32 = signal.sosfilt(sos, x).astype(np.float32)
    return out

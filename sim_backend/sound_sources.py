"""Synthetic sound sources for the simulator, the tests and the audio evaluation.

Every source is rendered procedurally (no recordings ship with the project) from a
``numpy.random.Generator``, so the same generator state gives the same samples.
The renderings aim at the acoustic cues a classifier relies on, not at realism:

- falls are low-frequency thumps with a ~0.1 s decay; a box or a suitcase is a
  shorter, higher "thunk" (the benchmark's negative fall samples);
- alarms follow the standard temporal patterns: ISO 8201 temporal-three (T3) for
  smoke alarms and temporal-four (T4) for CO alarms, near 3.1 kHz, plus the 520 Hz
  square-wave T3 alarm used for people who are hard of hearing;
- voices are additive harmonic synthesis through formant resonances: a shouted
  "help!" (pitch 180-320 Hz), a scream (pitch 700-1100 Hz, rough), and ordinary
  conversational speech (pitch 100-170 Hz, short syllables);
- distractors that must not start a search: a door slam, clinking dishes, a TV,
  speech, footsteps and silence.

``SOURCE_LABELS`` gives each kind's AudioSet display name (the ground truth).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy import signal

FloatArray = NDArray[np.float64]

SOURCE_LABELS: dict[str, str] = {
    "person_fall": "Thump, thud",
    "box_fall": "Thunk",
    "suitcase_fall": "Thunk",
    "smoke_alarm_t3": "Smoke detector, smoke alarm",
    "co_alarm_t4": "Carbon monoxide detector",
    "low_freq_alarm_520": "Fire alarm",
    "help_call": "Shout",
    "scream": "Screaming",
    "door_slam": "Slam",
    "dishes": "Dishes, pots, and pans",
    "tv": "Television",
    "speech": "Speech",
    "footsteps": "Walk, footsteps",
    "silence": "Silence",
}

SOURCE_KINDS: tuple[str, ...] = tuple(SOURCE_LABELS)

# Kinds that stand for an emergency (or its benchmark negative, which sounds the same).
EMERGENCY_KINDS: frozenset[str] = frozenset(
    {
        "person_fall",
        "box_fall",
        "suitcase_fall",
        "smoke_alarm_t3",
        "low_freq_alarm_520",
        "help_call",
        "scream",
    }
)
DISTRACTOR_KINDS: frozenset[str] = frozenset(
    {"door_slam", "dishes", "tv", "speech", "footsteps", "silence"}
)

DEFAULT_DURATION: dict[str, float] = {
    "person_fall": 0.6,
    "box_fall": 0.4,
    "suitcase_fall": 0.5,
    "smoke_alarm_t3": 4.0,
    "co_alarm_t4": 4.0,
    "low_freq_alarm_520": 4.0,
    "help_call": 3.0,
    "scream": 2.5,
    "door_slam": 0.4,
    "dishes": 2.0,
    "tv": 4.0,
    "speech": 3.5,
    "footsteps": 3.5,
    "silence": 4.0,
}


def _time(n: int, rate: int) -> FloatArray:
    return np.arange(n, dtype=np.float64) / rate


def _place(out: FloatArray, burst: FloatArray, start: int) -> None:
    """Add ``burst`` into ``out`` at sample ``start``, clipping at the end."""
    if start >= out.size:
        return
    end = min(out.size, start + burst.size)
    out[start:end] += burst[: end - start]


def _band_noise(rng: np.random.Generator, n: int, rate: int, lo: float, hi: float) -> FloatArray:
    noise = rng.standard_normal(n)
    nyq = rate / 2.0
    hi = min(hi, 0.95 * nyq)
    if lo <= 0:
        sos = signal.butter(4, hi / nyq, btype="low", output="sos")
    else:
        sos = signal.butter(4, [lo / nyq, hi / nyq], btype="band", output="sos")
    out: FloatArray = signal.sosfilt(sos, noise)
    return out


def _modes(
    rate: int, length: float, freqs: list[float], taus: list[float], gains: list[float]
) -> FloatArray:
    """Sum of exponentially damped sinusoids (the modes of a struck body)."""
    t = _time(int(length * rate), rate)
    out = np.zeros_like(t)
    for f, tau, g in zip(freqs, taus, gains, strict=True):
        if f < rate / 2:
            out += g * np.sin(2 * np.pi * f * t) * np.exp(-t / tau)
    # A 2 ms attack avoids a click that would read as broadband energy.
    attack = np.minimum(1.0, t / 0.002)
    return out * attack


def _decaying_noise(
    rng: np.random.Generator, rate: int, length: float, lo: float, hi: float, tau: float
) -> FloatArray:
    n = int(length * rate)
    t = _time(n, rate)
    return _band_noise(rng, n, rate, lo, hi) * np.exp(-t / tau)


def _normalise(x: FloatArray, rng: np.random.Generator) -> NDArray[np.float32]:
    peak = float(np.max(np.abs(x))) if x.size else 0.0
    if peak <= 0:
        return x.astype(np.float32)
    return (x * (rng.uniform(0.5, 0.9) / peak)).astype(np.float32)


# ---------------------------------------------------------------- impacts


def _person_fall(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    out = np.zeros(n)
    t0 = int(0.02 * rate)
    body = _modes(
        rate,
        0.6,
        [rng.uniform(50, 75), rng.uniform(95, 135)],
        [rng.uniform(0.09, 0.13), rng.uniform(0.06, 0.09)],
        [1.0, 0.5],
    )
    body += 0.6 * _decaying_noise(rng, rate, 0.6, 0, 220, 0.06)
    _place(out, body, t0)
    # The head or a limb lands a moment later.
    limb = _modes(rate, 0.3, [rng.uniform(110, 150)], [0.04], [0.35])
    _place(out, limb, t0 + int(rng.uniform(0.08, 0.15) * rate))
    # Clothes and limbs scuffing on the floor.
    sc_len = 0.3
    scuffle = _band_noise(rng, int(sc_len * rate), rate, 300, 2500)
    scuffle *= 0.03 * np.hanning(scuffle.size)
    _place(out, scuffle, t0 + int(0.12 * rate))
    return out


def _box_fall(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    out = np.zeros(n)
    t0 = int(0.02 * rate)
    hit = _modes(
        rate,
        0.3,
        [rng.uniform(260, 380), rng.uniform(600, 850)],
        [rng.uniform(0.03, 0.045), 0.02],
        [1.0, 0.4],
    )
    hit += 0.4 * _decaying_noise(rng, rate, 0.3, 200, 1500, 0.02)
    _place(out, hit, t0)
    # Contents rattling.
    for _ in range(3):
        click = _decaying_noise(rng, rate, 0.03, 800, 3000, 0.005) * 0.08
        _place(out, click, t0 + int(rng.uniform(0.03, 0.2) * rate))
    return out


def _suitcase_fall(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    out = np.zeros(n)
    t0 = int(0.02 * rate)
    wheel = _decaying_noise(rng, rate, 0.05, 1000, 2500, 0.006) * 0.15
    _place(out, wheel, t0)
    body = _modes(
        rate,
        0.4,
        [rng.uniform(200, 260), rng.uniform(420, 560)],
        [rng.uniform(0.05, 0.07), 0.03],
        [1.0, 0.45],
    )
    body += 0.4 * _decaying_noise(rng, rate, 0.4, 150, 900, 0.03)
    _place(out, body, t0 + int(rng.uniform(0.03, 0.05) * rate))
    return out


def _door_slam(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    out = np.zeros(n)
    t0 = int(0.01 * rate)
    crack = _decaying_noise(rng, rate, 0.2, 600, 7000, rng.uniform(0.008, 0.014))
    panel = _modes(
        rate,
        0.3,
        # Inharmonic plate modes of a door panel.
        [rng.uniform(900, 1300), rng.uniform(2300, 2700), rng.uniform(3700, 4300)],
        [0.03, 0.025, 0.02],
        [0.4, 0.35, 0.25],
    )
    _place(out, crack, t0)
    _place(out, panel, t0)
    latch = _decaying_noise(rng, rate, 0.02, 3000, 7000, 0.003) * 0.6
    _place(out, latch, t0 + int(rng.uniform(0.04, 0.07) * rate))
    return out


def _dishes(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    out = np.zeros(n)
    count = int(rng.integers(4, 7))
    starts = np.sort(rng.uniform(0.02, max(0.05, n / rate - 0.35), count))
    for s in starts:
        f = rng.uniform(2200, 5500)
        # Inharmonic partials of a plate or glass ringing.
        partials = [f, f * rng.uniform(2.4, 2.6), f * rng.uniform(4.1, 4.5)]
        clink = _modes(rate, 0.35, partials, [0.12, 0.07, 0.05], [1.0, 0.5, 0.3])
        clink += 0.3 * _decaying_noise(rng, rate, 0.35, 2000, 7000, 0.004)
        _place(out, clink * rng.uniform(0.5, 1.0), int(s * rate))
    return out


def _footsteps(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    out = np.zeros(n)
    period = rng.uniform(0.45, 0.6)
    t = rng.uniform(0.05, 0.2)
    while t < n / rate - 0.1:
        step = _modes(
            rate, 0.12, [rng.uniform(80, 140), rng.uniform(250, 400)], [0.018, 0.01], [1.0, 0.4]
        )
        step += 0.3 * _decaying_noise(rng, rate, 0.12, 500, 4000, 0.004)
        _place(out, step * rng.uniform(0.7, 1.0), int(t * rate))
        t += period * rng.uniform(0.95, 1.05)
    return out


# ----------------------------------------------------------------- alarms


def _tone(rate: int, n: int, freq: float, square: bool) -> FloatArray:
    t = _time(n, rate)
    out = np.zeros(n)
    if square:
        # Odd harmonics of a band-limited square wave.
        k = 1
        while k * freq < rate / 2:
            out += np.sin(2 * np.pi * k * freq * t) / k
            k += 2
    else:
        # A piezo horn: strong fundamental and weaker harmonics.
        for k, g in ((1, 1.0), (2, 0.25), (3, 0.15)):
            if k * freq < rate / 2:
                out += g * np.sin(2 * np.pi * k * freq * t)
    return out


def _gate(rate: int, n: int, pattern: list[tuple[float, float]], period: float) -> FloatArray:
    """A 0/1 envelope repeating ``(on_start, on_end)`` segments every ``period`` s."""
    t = _time(n, rate) % period
    gate = np.zeros(n)
    for start, end in pattern:
        gate[(t >= start) & (t < end)] = 1.0
    # 3 ms ramps, as a real sounder has.
    ramp = int(0.003 * rate)
    if ramp > 1:
        win = np.hanning(2 * ramp + 1)
        gate = np.convolve(gate, win / win.sum(), mode="same")
    return gate


T3_PATTERN = [(0.0, 0.5), (1.0, 1.5), (2.0, 2.5)]
T3_PERIOD = 4.0
T4_PATTERN = [(0.0, 0.1), (0.2, 0.3), (0.4, 0.5), (0.6, 0.7)]
T4_PERIOD = 5.7


def _smoke_alarm(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    f = rng.uniform(3000, 3200)
    return _tone(rate, n, f, square=False) * _gate(rate, n, T3_PATTERN, T3_PERIOD)


def _co_alarm(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    f = rng.uniform(3000, 3200)
    return _tone(rate, n, f, square=False) * _gate(rate, n, T4_PATTERN, T4_PERIOD)


def _low_freq_alarm(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    f = rng.uniform(510, 530)
    return _tone(rate, n, f, square=True) * _gate(rate, n, T3_PATTERN, T3_PERIOD)


# ----------------------------------------------------------------- voices

# Formant centre frequencies (Hz) and bandwidths for a few vowels.
_VOWELS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "a": ((750.0, 1250.0, 2600.0), (90.0, 110.0, 160.0)),
    "e": ((550.0, 1800.0, 2550.0), (70.0, 100.0, 150.0)),
    "i": ((300.0, 2250.0, 3000.0), (60.0, 100.0, 150.0)),
    "o": ((500.0, 900.0, 2500.0), (70.0, 90.0, 150.0)),
    "u": ((330.0, 800.0, 2400.0), (60.0, 90.0, 150.0)),
    "shout_e": ((800.0, 1750.0, 2700.0), (100.0, 130.0, 180.0)),
    "scream": ((1000.0, 1700.0, 3200.0), (150.0, 200.0, 250.0)),
}


def _voiced(
    rng: np.random.Generator,
    rate: int,
    f0: FloatArray,
    vowel: str,
    tilt: float,
    jitter: float = 0.0,
) -> FloatArray:
    """Additive harmonic synthesis of a vowel with pitch contour ``f0`` (Hz per sample)."""
    n = f0.size
    if jitter > 0:
        # Slow random pitch wobble (roughness of a scream).
        wobble = _band_noise(rng, n, rate, 0, 30)
        wobble /= max(1e-9, float(np.std(wobble)))
        f0 = f0 * (1.0 + jitter * wobble)
    phase = 2 * np.pi * np.cumsum(f0) / rate
    centres, widths = _VOWELS[vowel]
    out = np.zeros(n)
    max_k = int(0.45 * rate / max(float(np.min(f0)), 50.0))
    for k in range(1, max_k + 1):
        fk = k * f0
        amp = k ** (-tilt) * (fk < 0.45 * rate)
        env = np.full(n, 0.05)
        for c, w in zip(centres, widths, strict=True):
            env += 1.0 / (1.0 + ((fk - c) / w) ** 2)
        out += amp * env * np.sin(k * phase)
    return out


def _envelope(n: int, rate: int, attack: float, release: float) -> FloatArray:
    t = _time(n, rate)
    dur = n / rate
    return np.clip(np.minimum(t / attack, (dur - t) / release), 0.0, 1.0)


def _help_call(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    out = np.zeros(n)
    base = rng.uniform(200, 260)
    t = 0.05
    while t < n / rate - 0.45:
        dur = rng.uniform(0.4, 0.55)
        m = int(dur * rate)
        u = np.linspace(0.0, 1.0, m)
        # "help!": a rise then a fall in pitch, staying within 180-320 Hz.
        f0 = np.clip(base * (1.0 + 0.2 * np.sin(np.pi * u) - 0.1 * u), 180, 320)
        # /h/ aspiration, the shouted vowel, then the /p/ release burst.
        word = _voiced(rng, rate, f0, "shout_e", tilt=0.7)
        word *= _envelope(m, rate, 0.04, 0.08)
        asp = _band_noise(rng, int(0.06 * rate), rate, 500, 5000) * 0.15
        _place(out, asp, int(t * rate))
        _place(out, word, int((t + 0.05) * rate))
        burst = _decaying_noise(rng, rate, 0.05, 1000, 6000, 0.01) * 0.3
        _place(out, burst, int((t + 0.05 + dur + 0.04) * rate))
        t += dur + rng.uniform(0.45, 0.7)
    return out


def _scream(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    out = np.zeros(n)
    t = 0.05
    while t < n / rate - 0.6:
        dur = min(rng.uniform(0.8, 1.2), n / rate - t - 0.05)
        m = int(dur * rate)
        u = np.linspace(0.0, 1.0, m)
        f0 = rng.uniform(750, 950) * (1.0 + 0.15 * np.sin(np.pi * u))
        cry = _voiced(rng, rate, f0, "scream", tilt=0.5, jitter=0.015)
        # Roughness: amplitude modulation near 60 Hz, as in real screams.
        cry *= 1.0 + 0.3 * np.sin(2 * np.pi * rng.uniform(50, 70) * _time(m, rate))
        cry *= _envelope(m, rate, 0.05, 0.15)
        cry += 0.05 * _band_noise(rng, m, rate, 1000, 6000) * _envelope(m, rate, 0.05, 0.15)
        _place(out, cry, int(t * rate))
        t += dur + rng.uniform(0.3, 0.5)
    return out


def _speech_track(rng: np.random.Generator, rate: int, n: int, base: float) -> FloatArray:
    """Conversational speech: short syllables, falling pitch, some fricatives."""
    out = np.zeros(n)
    vowels = ["a", "e", "i", "o", "u"]
    t = 0.05
    while t < n / rate - 0.3:
        syllables = int(rng.integers(2, 6))
        for j in range(syllables):
            dur = rng.uniform(0.1, 0.22)
            m = int(dur * rate)
            u = np.linspace(0.0, 1.0, m)
            start_f = base * (1.0 - 0.05 * j) * rng.uniform(0.95, 1.1)
            f0 = start_f * (1.0 - 0.12 * u)
            syl = _voiced(rng, rate, f0, str(rng.choice(vowels)), tilt=1.3)
            syl *= _envelope(m, rate, 0.02, 0.04)
            _place(out, syl, int(t * rate))
            t += dur
            if rng.random() < 0.4:
                fric = _band_noise(rng, int(0.06 * rate), rate, 3500, 7500) * 0.1
                _place(out, fric * np.hanning(fric.size), int(t * rate))
                t += 0.06
            t += rng.uniform(0.02, 0.06)
        t += rng.uniform(0.15, 0.35)
    return out


def _speech(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    return _speech_track(rng, rate, n, rng.uniform(100, 170))


def _tv(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    voice = _speech_track(rng, rate, n, rng.uniform(110, 200))
    # Background music: sustained chords, notes changing every ~0.5 s.
    music = np.zeros(n)
    t = 0.0
    while t < n / rate:
        dur = rng.uniform(0.4, 0.7)
        m = int(dur * rate)
        root = 220.0 * 2 ** (int(rng.integers(0, 12)) / 12)
        tt = _time(m, rate)
        chord = np.zeros(m)
        for ratio in (1.0, 1.26, 1.5):
            for k, g in ((1, 1.0), (2, 0.5), (3, 0.3), (4, 0.2)):
                f = root * ratio * k
                if f < rate / 2:
                    chord += g * np.sin(2 * np.pi * f * tt)
        _place(music, chord * _envelope(m, rate, 0.02, 0.05), int(t * rate))
        t += dur
    # A TV speaker: steady broadband hiss and a band-limited response.
    hiss = _band_noise(rng, n, rate, 200, 6000)
    mix = (
        voice / max(1e-9, float(np.std(voice)))
        + 0.6 * music / max(1e-9, float(np.std(music)))
        + 0.15 * hiss / max(1e-9, float(np.std(hiss)))
    )
    nyq = rate / 2
    sos = signal.butter(2, [150 / nyq, min(6500, 0.95 * nyq) / nyq], btype="band", output="sos")
    out: FloatArray = signal.sosfilt(sos, mix)
    return out


def _silence(rng: np.random.Generator, rate: int, n: int) -> FloatArray:
    # A very quiet room tone (-80 dBFS RMS) rather than digital zeros.
    return rng.standard_normal(n) * 1e-4


_RENDERERS: dict[str, Callable[[np.random.Generator, int, int], FloatArray]] = {
    "person_fall": _person_fall,
    "box_fall": _box_fall,
    "suitcase_fall": _suitcase_fall,
    "smoke_alarm_t3": _smoke_alarm,
    "co_alarm_t4": _co_alarm,
    "low_freq_alarm_520": _low_freq_alarm,
    "help_call": _help_call,
    "scream": _scream,
    "door_slam": _door_slam,
    "dishes": _dishes,
    "tv": _tv,
    "speech": _speech,
    "footsteps": _footsteps,
    "silence": _silence,
}


def render_source(
    kind: str, rate: int, rng: np.random.Generator, duration: float | None = None
) -> NDArray[np.float32]:
    """Render one source as mono float32 samples with a peak of 0.5-0.9.

    ``duration`` (s) defaults to the kind's natural length (``DEFAULT_DURATION``);
    one-shot sounds are zero-padded or cut to it, periodic ones (alarms, calls,
    footsteps) keep going. Silence is a -80 dBFS room tone.
    """
    if kind not in _RENDERERS:
        raise ValueError(f"unknown sound source kind {kind!r}; expected one of {SOURCE_KINDS}")
    if rate < 8000:
        raise ValueError(f"rate must be at least 8000 Hz, got {rate}")
    dur = DEFAULT_DURATION[kind] if duration is None else duration
    if not dur > 0:
        raise ValueError(f"duration must be positive, got {duration}")
    n = int(round(dur * rate))
    # One-shot sources are rendered at their natural length, then padded or cut.
    natural = max(n, int(round(DEFAULT_DURATION[kind] * rate)))
    x = _RENDERERS[kind](rng, rate, natural)[:n]
    if kind == "silence":
        return x.astype(np.float32)
    return _normalise(x, rng)


def mix_at(
    background: NDArray[np.float32], source: NDArray[np.float32], start: int, gain_db: float = 0.0
) -> NDArray[np.float32]:
    """Return ``background`` with ``source`` added at sample ``start``, scaled by ``gain_db``."""
    out = background.astype(np.float64).copy()
    _place(out, source.astype(np.float64) * 10 ** (gain_db / 20), start)
    return out.astype(np.float32)


def noise_floor(
    rate: int, seconds: float, level_dbfs: float, rng: np.random.Generator, pink: bool = False
) -> NDArray[np.float32]:
    """Background noise with RMS ``level_dbfs`` (white, or pink with ``pink=True``)."""
    n = int(round(seconds * rate))
    x = rng.standard_normal(n)
    if pink and n > 0:
        spec = np.fft.rfft(x)
        freqs = np.fft.rfftfreq(n, 1 / rate)
        spec[1:] /= np.sqrt(freqs[1:] / freqs[1])
        spec[0] = 0
        x = np.fft.irfft(spec, n)
    rms = float(np.sqrt(np.mean(x**2))) if n else 1.0
    return (x / max(rms, 1e-12) * 10 ** (level_dbfs / 20)).astype(np.float32)

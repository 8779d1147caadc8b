"""Sound-event detectors that need no model weights.

``DetectorBank`` labels a window with AudioSet display names from hand-made
features of a short-time spectrum (32 ms frames, 16 ms hop, at 16 kHz; other rates
are resampled first):

- alarms: frames where one narrow band (2.8-3.5 kHz, or 470-580 Hz for the
  low-frequency alarm) carries most of the energy at a steady pitch, then the
  on/off timing: temporal-three (0.5 s on / 0.5 s off x3, 1.5 s off) is a smoke or
  fire alarm, temporal-four (four 0.1 s pulses) a CO alarm ("Alarm");
- impacts: sharp onsets of unvoiced sound that only decay (no swelling again, as a
  syllable or a note does) within ~0.35 s, told apart by where their energy lies:
  below 160 Hz a "Thump, thud" (a body), 160 Hz-1 kHz a "Thunk" (a box, a suitcase;
  noisy, not a pitched chime, and dead within ~0.15 s), above 1 kHz a "Slam" or,
  ringing and repeated, "Dishes, pots, and pans"; short regular impacts are
  "Walk, footsteps"; impacts count less while someone talks or a TV plays;
- voices: frames with a harmonic pitch (autocorrelation); a high pitch is
  "Screaming", long loud voiced calls at 180-400 Hz a "Shout"/"Yell", short
  syllables "Speech"; continuous voice-and-music is "Television";
- "Silence": a quiet window with nothing above its own noise floor.

Every feature is relative to the window's own noise floor (a low percentile per
frequency band), so a source heard from another room, 20-30 dB down in background
noise, gets the same label as up close.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray
from scipy import signal

from perception.classifier import LabelScores, check_window

RATE = 16000
N_FFT = 512
HOP = 256
FRAME_S = HOP / RATE
_FREQS = np.fft.rfftfreq(N_FFT, 1 / RATE)
_WINDOW = np.hanning(N_FFT)
_EPS = 1e-12
_MIN_FLOOR = 4e-10

LABELS: tuple[str, ...] = (
    "Smoke detector, smoke alarm",
    "Fire alarm",
    "Alarm",
    "Carbon monoxide detector",
    "Thump, thud",
    "Thunk",
    "Slam",
    "Dishes, pots, and pans",
    "Walk, footsteps",
    "Screaming",
    "Shout",
    "Yell",
    "Children shouting",
    "Speech",
    "Television",
    "Music",
    "Silence",
)


def _bins(lo: float, hi: float) -> NDArray[np.bool_]:
    mask: NDArray[np.bool_] = (lo <= _FREQS) & (hi > _FREQS)
    return mask


_HIGH_ALARM = _bins(2800, 3500)
_LOW_ALARM = _bins(470, 580)
_BELOW_160 = _bins(0, 160)
_BELOW_1K = _bins(0, 1000)
_ABOVE_1K = _bins(1000, RATE / 2 + 1)
_MID_BAND = _bins(300, 3000)
_THUNK_BAND = _bins(50, 1000)
_FORMANT_BAND = _bins(150, 2000)
_ABOVE_150 = _bins(150, RATE / 2 + 1)
_VOICE_BAND = _bins(150, 4000)
_BANDS = [_bins(20, 300), _bins(300, 1000), _bins(1000, 3000), _bins(3000, RATE / 2 + 1)]


@dataclass(frozen=True)
class Runs:
    """Contiguous runs of True frames: start frame, length, and whether cut by an edge."""

    starts: NDArray[np.int64]
    lengths: NDArray[np.int64]
    clipped: NDArray[np.bool_]


def _runs(mask: NDArray[np.bool_]) -> Runs:
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    diff = np.diff(padded)
    starts = np.flatnonzero(diff == 1).astype(np.int64)
    ends = np.flatnonzero(diff == -1).astype(np.int64)
    clipped = (starts == 0) | (ends == mask.size)
    return Runs(starts, ends - starts, clipped)


def _long_runs(mask: NDArray[np.bool_], min_len: int) -> NDArray[np.bool_]:
    """``mask`` with runs shorter than ``min_len`` frames removed."""
    runs = _runs(mask)
    out = np.zeros_like(mask)
    for s, n in zip(runs.starts, runs.lengths, strict=True):
        if n >= min_len:
            out[s : s + n] = True
    return out


# A reverberant room keeps an alarm's band lit after each pulse ends (RT60 0.3 s
# stretched the simulator's 0.5 s T3 pulses to 0.75 s, past the pattern's limits, or
# split the tail off as a short pulse of its own): a frame is "on" only within this many
# dB of the median on-frame level over the preceding ``_REVERB_LOOKBACK`` frames (0.3 s).
# A median, not a maximum: a tone's onset can stand 20 dB over its steady level when the
# room's response has a notch at the tone's pitch.
_REVERB_TRIM_DB = 10.0
_REVERB_LOOKBACK = 19
# A room's notches chop a steady beep into pieces 0.1-0.2 s long with gaps of a few
# frames (RT60 0.5 s and up): gaps of at most this many frames (64 ms) inside a tone
# are bridged before the timing is checked. T4's 0.1 s gaps (6 frames) stay open.
_BRIDGE_FRAMES = 4


def _trim_reverb(
    mask: NDArray[np.bool_], level: NDArray[np.float64], drop_db: float
) -> NDArray[np.bool_]:
    """``mask`` without frames more than ``drop_db`` below the recent on-frames' median level."""
    if not mask.any():
        return mask
    on_level = np.where(mask, level, np.nan)
    padded = np.concatenate([np.full(_REVERB_LOOKBACK - 1, np.nan), on_level])
    recent = sliding_window_view(padded, _REVERB_LOOKBACK)
    ref = np.zeros(level.shape)
    # Every masked frame's own window holds at least that frame, so no all-NaN rows.
    ref[mask] = np.nanmedian(recent[mask], axis=1)
    out: NDArray[np.bool_] = mask & (level >= ref * 10.0 ** (-drop_db / 10.0))
    return out


def _bridge(mask: NDArray[np.bool_], max_gap: int) -> NDArray[np.bool_]:
    """``mask`` with off-runs of at most ``max_gap`` frames between two on-runs filled."""
    out = mask.copy()
    off = _runs(~mask)
    for s, n in zip(off.starts, off.lengths, strict=True):
        if n <= max_gap and s > 0 and s + n < mask.size:
            out[s : s + n] = True
    return out


def _flatness(x: NDArray[np.float64]) -> float:
    """Spectral flatness: geometric over arithmetic mean (1 for noise, near 0 for tones)."""
    x = x + _EPS
    return float(np.exp(np.mean(np.log(x))) / np.mean(x))


def _ramp(x: float, lo: float, hi: float) -> float:
    """0 below ``lo``, 1 above ``hi``, linear between (``lo > hi`` inverts it)."""
    if lo == hi:
        return float(x >= lo)
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


@dataclass(frozen=True)
class Spectrum:
    """Short-time power spectrum of a window and its noise floor."""

    power: NDArray[np.float64]  # (frames, bins)
    floor: NDArray[np.float64]  # (bins,)
    clean: NDArray[np.float64]  # power above twice the floor
    rms_db: float


def spectrum(mono: NDArray[np.float64]) -> Spectrum:
    """Power spectrogram of 16 kHz mono samples, with a per-bin noise floor."""
    if mono.size < N_FFT:
        mono = np.pad(mono, (0, N_FFT - mono.size))
    frames = sliding_window_view(mono, N_FFT)[::HOP]
    power = np.abs(np.fft.rfft(frames * _WINDOW, axis=1)) ** 2 / N_FFT
    # The 15th percentile per bin is the background between events (robust to 50 %
    # duty alarms); noise power per bin is exponential, whose 15th percentile is 0.1625
    # of its mean. A -90 dBFS floor keeps digital silence from making everything loud.
    k = max(0, int(0.15 * (power.shape[0] - 1)))
    floor = np.maximum(np.partition(power, k, axis=0)[k] / 0.1625, _MIN_FLOOR)
    clean = np.maximum(power - 2.0 * floor, 0.0)
    rms = float(np.sqrt(np.mean(mono**2)))
    return Spectrum(power, floor, clean, 20 * np.log10(rms + _EPS))


class DetectorBank:
    """Weight-free detectors for alarms, impacts, voices and silence."""

    name = "detectors"

    def __init__(self, top_k: int = 10) -> None:
        if top_k < 1:
            raise ValueError(f"top_k must be >= 1, got {top_k}")
        self.top_k = top_k
        # Features behind the last window's scores, for logs and tuning.
        self.last_features: dict[str, float] = {}

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        mono = check_window(window, rate)
        if rate != RATE:
            g = int(np.gcd(int(rate), RATE))
            mono = signal.resample_poly(mono, RATE // g, int(rate) // g)
        scores = self.scores(mono)
        ranked = sorted(scores.items(), key=lambda kv: (-kv[1], kv[0]))
        return [(label, float(score)) for label, score in ranked[: self.top_k]]

    # ------------------------------------------------------------ features

    def scores(self, mono: NDArray[np.float64]) -> dict[str, float]:
        """Score of every label in ``LABELS`` for 16 kHz mono samples."""
        spec = spectrum(mono)
        self.last_features = {"rms_db": spec.rms_db}
        out = dict.fromkeys(LABELS, 0.0)
        # Signal-to-floor ratio per frame and band: a quiet thump stands out in its band.
        snr = np.stack([spec.clean[:, b].sum(axis=1) / spec.floor[b].sum() for b in _BANDS], axis=1)
        active = snr.max(axis=1) > 4.0
        loudest_db = 10 * np.log10(float(snr.max()) + _EPS)

        alarm = self._alarms(spec, out)
        voiced, f0, periodic = self._voicing(spec, active)
        voiced_runs = _long_runs(voiced, 3)
        # Absolute frame levels: a TV never pauses, speech and impacts drop to the
        # background between sounds (a faint source in noise also looks continuous).
        frame_db = 10 * np.log10(spec.power.sum(axis=1) + _MIN_FLOOR * _FREQS.size)
        spread = float(np.percentile(frame_db, 90) - np.percentile(frame_db, 10))
        continuous = _ramp(spread, 14.0, 10.0)
        self.last_features["spread"] = spread
        self._impacts(spec, snr, voiced_runs, periodic, out, alarm)
        self._voices(active, voiced_runs, f0, out, alarm, continuous)
        # Syllable and note onsets look like soft impacts: while someone talks (or a
        # TV plays) an impact needs to be more than that to count.
        talk = _ramp(float(voiced_runs.sum()) * FRAME_S, 0.3, 0.8)
        for label in ("Thump, thud", "Thunk", "Slam", "Dishes, pots, and pans"):
            out[label] *= (1.0 - 0.7 * talk) * (1.0 - out["Television"])

        quiet = _ramp(spec.rms_db, -38.0, -50.0)
        nothing = _ramp(loudest_db, 14.0, 8.0)
        self.last_features["loudest_db"] = loudest_db
        out["Silence"] = max(quiet * nothing, _ramp(spec.rms_db, -65.0, -75.0))
        if out["Silence"] > 0.5:
            for label in LABELS:
                if label != "Silence":
                    out[label] *= 1.0 - out["Silence"]
        return out

    def alarm_scores(self, mono: NDArray[np.float64]) -> dict[str, float]:
        """The alarm-pattern labels alone (T3/T4 timing) for 16 kHz mono samples."""
        out = dict.fromkeys(LABELS, 0.0)
        self._alarms(spectrum(mono), out)
        return {
            k: out[k]
            for k in (
                "Smoke detector, smoke alarm",
                "Fire alarm",
                "Alarm",
                "Carbon monoxide detector",
            )
        }

    def _alarms(self, spec: Spectrum, out: dict[str, float]) -> float:
        """Score T3/T4 patterns; return the strongest alarm score (to damp other labels)."""
        total = spec.power.sum(axis=1) + _EPS
        best = 0.0
        for band, high in ((_HIGH_ALARM, True), (_LOW_ALARM, False)):
            band_power = spec.power[:, band]
            energy = band_power.sum(axis=1)
            on: NDArray[np.bool_] = (energy / total > (0.55 if high else 0.45)) & (
                energy > 10.0 * spec.floor[band].sum()
            )
            on = _trim_reverb(on, energy, _REVERB_TRIM_DB)
            peak = np.argmax(band_power, axis=1)
            lit = on
            if not high:
                # The 520 Hz sounder is a square wave: odd harmonics only. A musical note
                # or a voice near 520 Hz has a strong second harmonic.
                f_bin = np.flatnonzero(band)[0] + peak
                rows = np.arange(f_bin.size)
                second = np.max(
                    [
                        spec.power[rows, np.clip(2 * f_bin + d, 0, _FREQS.size - 1)]
                        for d in (-1, 0, 1)
                    ],
                    axis=0,
                )
                third = np.max(
                    [
                        spec.power[rows, np.clip(3 * f_bin + d, 0, _FREQS.size - 1)]
                        for d in (-1, 0, 1)
                    ],
                    axis=0,
                )
                on &= second < third
                lit = on
            on = _bridge(on, _BRIDGE_FRAMES)
            t3, t4 = _pattern_scores(_runs(on), peak, energy, lit)
            if high:
                out["Smoke detector, smoke alarm"] = max(out["Smoke detector, smoke alarm"], t3)
                out["Fire alarm"] = max(out["Fire alarm"], 0.8 * t3, 0.3 * t4)
                out["Alarm"] = max(out["Alarm"], 0.7 * t3, 0.9 * t4)
                out["Carbon monoxide detector"] = max(out["Carbon monoxide detector"], t4)
                out["Smoke detector, smoke alarm"] = max(
                    out["Smoke detector, smoke alarm"], 0.4 * t4
                )
            else:
                out["Fire alarm"] = max(out["Fire alarm"], t3)
                out["Smoke detector, smoke alarm"] = max(
                    out["Smoke detector, smoke alarm"], 0.8 * t3
                )
                out["Alarm"] = max(out["Alarm"], 0.7 * t3, 0.7 * t4)
                out["Carbon monoxide detector"] = max(out["Carbon monoxide detector"], 0.8 * t4)
            best = max(best, t3, t4)
        return best

    def _voicing(
        self, spec: Spectrum, active: NDArray[np.bool_]
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.bool_]]:
        """Per-frame voicing (harmonic pitch 80-1200 Hz), pitch in Hz, and a weaker
        periodicity flag (no level or harmonic-count gate) for faint voices."""
        band = spec.clean * _VOICE_BAND
        # Autocorrelation from the power spectrum (Wiener-Khinchin); the Hann taper keeps
        # the circular wrap-around small for lags under N_FFT / 2.
        ac = np.fft.irfft(band, n=N_FFT, axis=1)
        ac0 = ac[:, :1] + _EPS
        lo, hi = int(RATE / 1200), int(RATE / 80)
        # Undo the Hann window's taper of long lags so high lags are not penalised.
        win_ac = np.correlate(_WINDOW, _WINDOW, mode="full")[N_FFT - 1 :]
        norm = ac[:, lo:hi] / ac0 / (win_ac[lo:hi] / win_ac[0])
        # The first autocorrelation peak close to the highest one is the period; the
        # highest alone is often a multiple of it (a subharmonic).
        inner = norm[:, 1:-1]
        peaks = (inner > norm[:, :-2]) & (inner >= norm[:, 2:])
        peak_vals = np.where(peaks, inner, -1.0)
        best = peak_vals.max(axis=1, keepdims=True)
        first = np.argmax(peaks & (inner >= 0.85 * best), axis=1)
        lag = first + lo + 1
        strength = np.maximum(peak_vals[np.arange(norm.shape[0]), first], 0.0)
        f0 = RATE / lag.astype(np.float64)
        # A pure tone or a struck plate also autocorrelates: a voice has energy at
        # several of its first six harmonics (best of the three nearest bins each) and
        # little between them.
        step = RATE / N_FFT
        rows = np.arange(band.shape[0])[:, None]
        harmonic_bins = np.rint(np.outer(f0, np.arange(1, 7)) / step).astype(np.int64)
        hp = np.zeros(harmonic_bins.shape)
        for shift in (-1, 0, 1):
            idx = np.clip(harmonic_bins + shift, 0, _FREQS.size - 1)
            hp = np.maximum(hp, band[rows, idx])
        between = np.clip(
            np.rint(np.outer(f0, np.arange(1, 6) + 0.5) / step).astype(np.int64),
            0,
            _FREQS.size - 1,
        )
        harmonics = (hp > 0.01 * hp.max(axis=1, keepdims=True) + _EPS).sum(axis=1)
        hnr = hp[:, :5].sum(axis=1) / (band[rows, between].sum(axis=1) + _EPS)
        # Voices carry their formants below 2 kHz; ringing dishes do not.
        formant = spec.clean[:, _FORMANT_BAND].sum(axis=1) / (
            spec.clean[:, _ABOVE_150].sum(axis=1) + _EPS
        )
        periodic: NDArray[np.bool_] = (
            (strength > 0.6) & (harmonics >= 3) & (hnr > 2.0) & (formant > 0.3)
        )
        voiced = active & (strength > 0.5) & (harmonics >= 3) & (hnr > 3.0) & (formant > 0.3)
        # Close one-frame gaps (roughness and jitter break a scream's periodicity).
        gap = ~voiced[1:-1] & voiced[:-2] & voiced[2:]
        voiced[1:-1] |= gap
        return voiced, f0, periodic

    def _impacts(
        self,
        spec: Spectrum,
        snr: NDArray[np.float64],
        voiced_runs: NDArray[np.bool_],
        periodic: NDArray[np.bool_],
        out: dict[str, float],
        alarm: float,
    ) -> None:
        """Score impacts from sharp onsets in any band of ``snr`` (frames, bands)."""
        n = snr.shape[0]
        # An impact rises out of the background: compare with frames t-9 .. t-2 (the
        # frame just before may already hold the attack), so a note or a syllable that
        # follows another one is not an onset.
        prev = np.concatenate((np.zeros((9, snr.shape[1])), snr))
        prior = sliding_window_view(prev, 8, axis=0)[:n].max(axis=2)
        rise = ((snr > 8.0 * prior + 2.0) & (snr > 10.0)).any(axis=1)
        onsets = np.flatnonzero(rise)
        # Keep the first frame of each onset cluster.
        if onsets.size:
            onsets = onsets[np.concatenate(([True], np.diff(onsets) > 4))]
        track = snr.max(axis=1)
        events: list[tuple[float, float, float, float, float, int, float, float]] = []
        for o in onsets:
            seg = slice(o, min(n, o + 22))
            energies = track[seg]
            peak_i = int(np.argmax(energies[:6]))
            peak = energies[peak_i]
            after = energies[peak_i:]
            # Decay: time to fall 15 dB, or back to the noise floor if it is quieter.
            below = np.flatnonzero(after < max(peak / 31.6, 2.0))
            # Voiced or sustained sounds are not impacts.
            around = slice(max(0, o - 2), o + 8)
            if below.size == 0 or voiced_runs[around].mean() > 0.4 or periodic[around].mean() > 0.6:
                continue
            decay_frames = int(below[0])
            s = spec.clean[o : o + max(2, min(decay_frames, 12))].sum(axis=0)
            total = float(s.sum()) + _EPS
            low = float(s[_BELOW_160].sum()) / (float(s[_BELOW_1K].sum()) + _EPS)
            high = float(s[_ABOVE_1K].sum()) / total
            mid = float(s[_MID_BAND].sum()) / total
            # A box or a bag hitting the floor is noisy; a chime or a mallet note is a
            # few pure partials (spectral flatness near 0).
            # Measured on the floor-subtracted spectrum and on one with only the mean
            # noise removed (which keeps a faint impact's noisy part); the larger counts.
            span = slice(o, o + max(2, min(decay_frames, 12)))
            soft = np.maximum(spec.power[span] - spec.floor, 0.0).sum(axis=0)
            flat = max(_flatness(s[_THUNK_BAND]), _flatness(soft[_THUNK_BAND]))
            hs = s[_ABOVE_1K]
            # A falling body only decays; a syllable or a note swells again. A running
            # max over three frames (48 ms): a 60 Hz thump beats against 32 ms frames, and
            # a body's second knock within that span dipped or not depending on where the
            # frames fell, so the same fall was heard in every other window.
            tail = np.maximum(np.maximum(after[:-2], after[1:-1]), after[2:])
            tail = tail[: min(decay_frames, 5)]
            swells = tail.size > 1 and bool(
                np.any(tail[1:] > 1.5 * np.minimum.accumulate(tail)[:-1])
            )
            if high < 0.5 and swells:
                continue
            peaky = float(hs.max() / (hs.mean() + _EPS)) if hs.size else 0.0
            events.append(
                (low, high, decay_frames * FRAME_S, peaky, float(peak), int(o), mid, flat)
            )
        if not events:
            return
        strongest = max(events, key=lambda e: e[4])
        low, high, decay, peaky, _, _, mid, flat = strongest
        damp = 1.0 - alarm
        thudness = _ramp(high, 0.5, 0.2)
        sustained = _ramp(decay, 0.03, 0.06)
        thump = thudness * sustained * _ramp(low, 0.25, 0.5)
        # A box or a suitcase is dead within ~0.15 s; a chime or a word rings on.
        short = _ramp(decay, 0.2, 0.15)
        thunk = thudness * sustained * short * _ramp(low, 0.5, 0.25) * _ramp(flat, 0.008, 0.02)
        hf = _ramp(high, 0.3, 0.6)
        ringing = _ramp(peaky, 6.0, 12.0) * _ramp(decay, 0.06, 0.12)
        hf_events = sum(1 for e in events if e[1] > 0.5)
        dishes = hf * max(ringing, _ramp(hf_events, 2.0, 4.0) * 0.8)
        # A slam is broadband; a fricative ("s", "sh") has nothing below 3 kHz.
        slam = hf * (1.0 - dishes) * _ramp(hf_events, 3.0, 2.0) * _ramp(mid, 0.1, 0.25)
        # Footsteps: several short, similar, evenly spaced low impacts (a missed step
        # doubles a gap, so gaps are compared as multiples of the shortest).
        loud = max(e[4] for e in events)
        steps = [e for e in events if e[1] < 0.5 and e[4] > 0.05 * loud]
        walk = 0.0
        if len(steps) >= 3:
            gaps = np.diff([e[5] for e in steps]) * FRAME_S
            base = float(np.median(gaps))
            multiple = gaps / max(base, _EPS)
            fits = (np.abs(multiple - np.rint(multiple)) < 0.2) & (np.rint(multiple) >= 1)
            regular = _ramp(float(fits.mean()), 0.5, 0.8)
            spacing = _ramp(base, 0.25, 0.35) * _ramp(base, 1.0, 0.8)
            walk = regular * spacing * _ramp(len(steps), 2.0, 4.0)
            thump *= 1.0 - walk
            thunk *= 1.0 - walk
        self.last_features.update(
            impacts=len(events), low=low, high=high, decay=decay, peaky=peaky, walk=walk, flat=flat
        )
        out["Thump, thud"] = damp * max(thump, 0.6 * thunk)
        out["Thunk"] = damp * max(thunk, 0.6 * thump)
        out["Slam"] = damp * slam
        out["Dishes, pots, and pans"] = damp * dishes
        out["Walk, footsteps"] = damp * walk

    def _voices(
        self,
        active: NDArray[np.bool_],
        voiced: NDArray[np.bool_],
        f0: NDArray[np.float64],
        out: dict[str, float],
        alarm: float,
        continuous: float,
    ) -> None:
        runs = _runs(voiced)
        if runs.starts.size == 0:
            return
        total_voiced = float(runs.lengths.sum()) * FRAME_S
        pitch = float(np.median(f0[voiced]))
        longest = float(runs.lengths.max()) * FRAME_S
        median_run = float(np.median(runs.lengths)) * FRAME_S
        self.last_features.update(
            voiced_s=total_voiced, pitch=pitch, longest=longest, median_run=median_run
        )
        presence = _ramp(total_voiced, 0.15, 0.4) * (1.0 - alarm)
        scream = presence * _ramp(pitch, 450.0, 600.0) * _ramp(longest, 0.15, 0.3)
        shouty = _ramp(pitch, 165.0, 185.0) * _ramp(pitch, 450.0, 400.0)
        shout = presence * shouty * _ramp(median_run, 0.2, 0.3)
        # A TV: voice over music that never pauses (small frame-level dynamic range).
        tv = presence * continuous
        self.last_features["active"] = float(active.mean())
        speech = presence * (1.0 - max(scream, shout, tv)) * 0.9
        out["Screaming"] = scream
        out["Shout"] = shout
        out["Yell"] = max(0.8 * shout, 0.6 * scream)
        out["Children shouting"] = 0.3 * max(shout, scream)
        out["Speech"] = max(speech, 0.6 * shout, 0.5 * tv)
        out["Television"] = tv
        out["Music"] = 0.7 * tv


def _steady(
    peak: NDArray[np.int64], level: NDArray[np.float64], s: int, n: int, lit: NDArray[np.bool_]
) -> bool:
    """A sounder's pulse keeps its pitch and its level; a ringing glass decays.

    Only the frames that were lit count for the pitch (bridged gaps have none)."""
    seg = peak[s : s + n][lit[s : s + n]]
    if seg.size == 0 or np.ptp(seg) > 2:
        return False
    third = max(1, n // 3)
    head = float(np.median(level[s : s + third]))
    tail = float(np.median(level[s + n - third : s + n]))
    return tail > 0.16 * head  # within 8 dB


def _pattern_scores(
    runs: Runs,
    peak: NDArray[np.int64],
    level: NDArray[np.float64],
    lit: NDArray[np.bool_] | None = None,
) -> tuple[float, float]:
    """Temporal-three and temporal-four scores from on-runs of a tonal band."""
    if runs.starts.size == 0:
        return 0.0, 0.0
    dur = runs.lengths * FRAME_S
    if lit is None:
        lit = np.ones(peak.shape, dtype=bool)
    steady = np.array(
        [_steady(peak, level, s, n, lit) for s, n in zip(runs.starts, runs.lengths, strict=True)]
    )
    gaps = (runs.starts[1:] - (runs.starts[:-1] + runs.lengths[:-1])) * FRAME_S

    def score(
        on: tuple[float, float], off: list[tuple[float, float]], need: int, min_on: int
    ) -> float:
        full = ~runs.clipped
        good_on = steady & (dur >= on[0]) & (dur <= on[1])
        # A run cut by the window edge may be short, never long.
        bad = full & ~good_on & (dur > 0.04)
        bad |= runs.clipped & (dur > on[1])
        good_gap = np.zeros(gaps.size, dtype=bool)
        for lo, hi in off:
            good_gap |= (gaps >= lo) & (gaps <= hi)
        n_on = int(np.sum(full & good_on))
        n_gap = int(np.sum(good_gap))
        if n_on < min_on or n_gap == 0:
            return 0.0
        regular = 1.0 - float(bad.sum()) / float(runs.starts.size)
        return float(min(1.0, (n_on + n_gap) / need)) * regular

    t3 = score((0.4, 0.65), [(0.35, 0.7), (1.2, 1.8)], 4, min_on=2)
    t4 = score((0.05, 0.17), [(0.05, 0.17)], 5, min_on=3)
    return t3, t4

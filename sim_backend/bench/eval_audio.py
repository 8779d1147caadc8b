"""Audio trigger evaluation on rendered sounds (``eval audio --synthetic``).

    home-emergency eval audio --synthetic [--out DIR] [--seconds-of-background N]
                              [--seeds K] [--no-cnn] [--rendered-only]

``eval audio`` without ``--synthetic`` is the held-out evaluation on real
recordings (:mod:`sim_backend.bench.eval_heldout`). This one is the quick check of
the weight-free detector bank on the simulator's own renderings:

Each sample is one 4 s window at 16 kHz: a source at 0, 10, 20 or 30 dB of
attenuation (as if heard from another room) in white or pink noise at -50 dBFS,
classified by the detector bank and matched against the default trigger lists.

- positives: rendered falls (person, box, suitcase: the benchmark's negative falls
  sound the same), alarms (T3 at 3.1 kHz and at 520 Hz), a shouted "help!" and a
  scream; plus "help" spoken by ``espeak-ng`` when it is installed;
- negatives: rendered door slams, dishes, TV, speech, footsteps and silence;
  ordinary sentences spoken by ``espeak-ng``; the recorded desktop sounds of
  Debian's ``sound-theme-freedesktop`` (decoded with ``oggdec``) when present;
- false alarms per hour: a stream of negatives (N seconds, with gaps) slid through
  at a 1 s hop with the trigger debounce, as the robot would listen.

``ms_per_window`` times each backend (the CNN with random weights: cost only).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import signal
from scipy.io import wavfile

from perception.classifier import SoundClassifier
from perception.detectors import DetectorBank
from perception.triggers import CLASS_NAMES, TriggerRules
from sim_backend.bench.audio_cost import measure
from sim_backend.sound_sources import mix_at, noise_floor, render_source

RATE = 16000
WINDOW_S = 4.0
ATTENUATIONS_DB = (0.0, 10.0, 20.0, 30.0)
NOISE_DBFS = -50.0
FREEDESKTOP = Path("/usr/share/sounds/freedesktop/stereo")

POSITIVE_KINDS: dict[str, tuple[str, ...]] = {
    "fall": ("person_fall", "box_fall", "suitcase_fall"),
    "fire": ("smoke_alarm_t3", "low_freq_alarm_520"),
    "distress": ("help_call", "scream"),
}
NEGATIVE_KINDS: tuple[str, ...] = ("door_slam", "dishes", "tv", "speech", "footsteps", "silence")
PERIODIC = {"smoke_alarm_t3", "low_freq_alarm_520", "tv"}

HELP_PHRASES = ("help!", "help me!", "help! somebody help!")
SENTENCES = (
    "the weather is nice today",
    "dinner will be ready in ten minutes",
    "I will call you back later",
    "where did you put the car keys",
    "let us watch a movie tonight",
    "the package arrived this morning",
)


@dataclass(frozen=True)
class Clip:
    """A mono 16 kHz sound, its true class (None: no emergency) and where it came from."""

    samples: NDArray[np.float32]
    truth: str | None
    source: str


def _to_rate(x: NDArray[np.float64], rate: int) -> NDArray[np.float32]:
    if rate != RATE:
        g = int(np.gcd(rate, RATE))
        x = signal.resample_poly(x, RATE // g, rate // g)
    peak = float(np.max(np.abs(x))) if x.size else 0.0
    out: NDArray[np.float32] = (x / peak * 0.7 if peak > 0 else x).astype(np.float32)
    return out


def read_wav(path: Path) -> NDArray[np.float32]:
    """A WAV file as mono 16 kHz float32 with a 0.7 peak."""
    rate, data = wavfile.read(path)
    x = np.asarray(data, dtype=np.float64)
    if np.issubdtype(data.dtype, np.integer):
        x /= float(np.iinfo(data.dtype).max)
    if x.ndim == 2:
        x = x.mean(axis=1)
    return _to_rate(x, int(rate))


def espeak_clips(notes: list[str]) -> list[Clip]:
    """Spoken calls for help and ordinary sentences, if espeak-ng is installed."""
    exe = shutil.which("espeak-ng")
    if exe is None:
        notes.append("espeak-ng not installed (apt-get install espeak-ng): spoken samples skipped")
        return []
    clips: list[Clip] = []
    # (pitch 0-99, words per minute, voice): a raised, fast voice for calls for help.
    help_voices = (("90", "170", "en-us"), ("75", "160", "en-gb"), ("99", "180", "en-us+f3"))
    normal_voices = (("50", "160", "en-us"), ("40", "150", "en-gb"), ("60", "170", "en-us+f3"))
    with tempfile.TemporaryDirectory() as tmp:
        jobs: list[tuple[str, tuple[str, str, str], str | None]] = [
            (p, v, "distress") for p in HELP_PHRASES for v in help_voices
        ]
        jobs += [(s, v, None) for s in SENTENCES for v in normal_voices]
        for i, (text, (pitch, speed, voice), truth) in enumerate(jobs):
            path = Path(tmp) / f"{i}.wav"
            cmd = [exe, "-v", voice, "-p", pitch, "-s", speed, "-a", "200", "-w", str(path), text]
            done = subprocess.run(cmd, capture_output=True, timeout=30, check=False)
            if done.returncode != 0 or not path.exists():
                notes.append(f"espeak-ng failed for {text!r}: {done.stderr.decode()[:100]}")
                continue
            group = "espeak_help" if truth else "espeak_sentence"
            clips.append(Clip(read_wav(path)[: int(WINDOW_S * RATE)], truth, f"{group}:{text}"))
    return clips


def freedesktop_clips(notes: list[str]) -> list[Clip]:
    """Recorded desktop sounds (bells, chimes, a camera shutter): all non-emergencies."""
    files = sorted(FREEDESKTOP.glob("*.oga")) if FREEDESKTOP.is_dir() else []
    if not files:
        notes.append(
            "no recorded sounds: apt-get install sound-theme-freedesktop vorbis-tools "
            "to add /usr/share/sounds/freedesktop"
        )
        return []
    exe = shutil.which("oggdec")
    if exe is None:
        notes.append("oggdec not installed (apt-get install vorbis-tools): .oga files skipped")
        return []
    clips: list[Clip] = []
    with tempfile.TemporaryDirectory() as tmp:
        for f in files:
            out = Path(tmp) / (f.stem + ".wav")
            done = subprocess.run(
                [exe, "-Q", "-o", str(out), str(f)], capture_output=True, timeout=30, check=False
            )
            if done.returncode != 0:
                notes.append(f"oggdec failed on {f.name}")
                continue
            clips.append(Clip(read_wav(out)[: int(WINDOW_S * RATE)], None, f"freedesktop:{f.stem}"))
    return clips


def rendered_clips(seeds: int) -> list[Clip]:
    clips: list[Clip] = []
    for cls, kinds in POSITIVE_KINDS.items():
        for kind in kinds:
            for seed in range(seeds):
                rng = np.random.default_rng(1000 + seed)
                dur = WINDOW_S if kind in PERIODIC else None
                clips.append(Clip(render_source(kind, RATE, rng, dur), cls, kind))
    for kind in NEGATIVE_KINDS:
        for seed in range(seeds):
            rng = np.random.default_rng(2000 + seed)
            dur = WINDOW_S if kind in PERIODIC else None
            clips.append(Clip(render_source(kind, RATE, rng, dur), None, kind))
    return clips


def place(clip: Clip, atten_db: float, pink: bool, rng: np.random.Generator) -> NDArray[np.float32]:
    """A (frames, 1) 4 s window holding ``clip`` ``atten_db`` down in -50 dBFS noise."""
    n = int(WINDOW_S * RATE)
    bg = noise_floor(RATE, WINDOW_S, NOISE_DBFS, rng, pink=pink)
    spare = n - clip.samples.size
    start = int(rng.integers(0, min(spare, RATE // 2) + 1)) if spare > 0 else 0
    return mix_at(bg, clip.samples[:n], start, -atten_db)[:, None]


def classify_all(
    clf: SoundClassifier, clips: list[Clip], seed: int
) -> Iterator[tuple[Clip, float, bool, str | None]]:
    """(clip, attenuation, pink noise, triggered class) for every clip and condition."""
    rng = np.random.default_rng(seed)
    for clip in clips:
        for atten in ATTENUATIONS_DB:
            pink = bool(rng.integers(0, 2))
            labels = clf.classify(place(clip, atten, pink, rng), RATE)
            hit = TriggerRules().match(labels, 0.0)
            yield clip, atten, pink, (hit[0] if hit else None)


def background_stream(seconds: float, extra: list[Clip], seed: int) -> NDArray[np.float32]:
    """Non-emergency sounds one after another with gaps, at random levels, in noise."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    out = noise_floor(RATE, seconds, NOISE_DBFS, rng, pink=True)
    t = 0
    pool = list(NEGATIVE_KINDS) + [f"extra:{i}" for i in range(len(extra))]
    while t < n:
        pick = pool[int(rng.integers(0, len(pool)))]
        if pick.startswith("extra:"):
            src = extra[int(pick.split(":")[1])].samples
        else:
            dur = float(rng.uniform(2.0, 8.0)) if pick in ("tv", "speech", "footsteps") else None
            src = render_source(pick, RATE, rng, dur)
        out = mix_at(out, src, t, -float(rng.uniform(0.0, 30.0)))
        t += src.size + int(rng.uniform(0.5, 4.0) * RATE)
    return out


def false_alarms_per_hour(clf: SoundClassifier, stream: NDArray[np.float32]) -> tuple[float, int]:
    rules = TriggerRules()
    n_win, hop = int(WINDOW_S * RATE), RATE
    count = 0
    for start in range(0, stream.size - n_win + 1, hop):
        if rules.match(clf.classify(stream[start : start + n_win, None], RATE), start / RATE + 4):
            count += 1
    hours = stream.size / RATE / 3600.0
    return count / hours, count


def _rate(hits: list[bool]) -> dict[str, float | int]:
    return {"rate": round(sum(hits) / len(hits), 4) if hits else float("nan"), "n": len(hits)}


def plot_report(report: dict[str, object], path: Path) -> Path:
    """Recall by class × level (higher is better) and false triggers by source (lower is
    better), with the number of windows behind each cell."""
    from matplotlib.figure import Figure

    from interfaces.files import atomic_write_bytes

    recall = report["recall_by_class_and_level"]
    false = report["false_triggers_by_source"]
    assert isinstance(recall, dict) and isinstance(false, dict)
    classes = list(recall)
    levels = list(next(iter(recall.values()))) if recall else []
    fig = Figure(figsize=(12, 4.8), constrained_layout=True)
    left, right = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.2, 1]})
    grid = np.array([[recall[c][lv]["rate"] for lv in levels] for c in classes], dtype=float)
    image = left.imshow(grid, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    for i, c in enumerate(classes):
        for j, lv in enumerate(levels):
            cell = recall[c][lv]
            text = "–" if cell["n"] == 0 else f"{cell['rate']:.2f}\nn={cell['n']}"
            dark = cell["n"] == 0 or cell["rate"] < 0.6  # viridis is light at the top
            left.text(
                j, i, text, ha="center", va="center", fontsize=7, color="white" if dark else "black"
            )
    left.set_xticks(range(len(levels)), [f"−{lv} dB" for lv in levels])
    left.set_yticks(range(len(classes)), classes)
    left.set_xlabel(f"sound level below full scale (noise floor {NOISE_DBFS:.0f} dBFS)")
    left.set_title("Recall by class and level (higher is better)")
    fig.colorbar(image, ax=left, shrink=0.8, label="recall")
    names = sorted(false, key=lambda s: -false[s]["rate"])
    rates = [false[s]["rate"] for s in names]
    right.barh(range(len(names)), rates, color="#c0392b")
    for k, s in enumerate(names):
        right.text(
            rates[k] + 0.01, k, f"{rates[k]:.2f} (n={false[s]['n']})", va="center", fontsize=7
        )
    right.set_yticks(range(len(names)), names)
    right.invert_yaxis()
    right.set_xlim(0, 1.15)
    right.set_xlabel("fraction of windows that triggered")
    right.set_title("False triggers by source (lower is better)")
    fig.suptitle("Sound-event detection (detector bank)")
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    atomic_write_bytes(path, buf.getvalue())
    return path


def _group(clip: Clip) -> str:
    return clip.source.split(":")[0]


def evaluate(
    seconds_of_background: float, seeds: int, time_cnn: bool, real_sounds: bool = True
) -> tuple[dict[str, object], str]:
    """The ``audio_eval.json`` report and a Markdown summary."""
    notes: list[str] = []
    real = espeak_clips(notes) + freedesktop_clips(notes) if real_sounds else []
    if not real_sounds:
        notes.append("--rendered-only: espeak-ng and recorded sounds left out")
    clips = rendered_clips(seeds) + real
    bank = DetectorBank()
    rows = list(classify_all(bank, clips, seed=7))
    report: dict[str, object] = {}
    table = ["| class | precision | recall | positives | triggers |", "|---|---|---|---|---|"]
    for cls in CLASS_NAMES:
        tp = sum(1 for c, _, _, p in rows if c.truth == cls and p == cls)
        fp = sum(1 for c, _, _, p in rows if c.truth != cls and p == cls)
        pos = sum(1 for c, _, _, _ in rows if c.truth == cls)
        precision = tp / (tp + fp) if tp + fp else 1.0
        recall = tp / pos if pos else 0.0
        report[cls] = {"precision": round(precision, 4), "recall": round(recall, 4)}
        table.append(f"| {cls} | {precision:.3f} | {recall:.3f} | {pos} | {tp + fp} |")
    # Recall by attenuation and by source, to show where it breaks down.
    by_level = [
        "",
        "| source | " + " | ".join(f"{a:.0f} dB" for a in ATTENUATIONS_DB) + " |",
        "|---|" + "---|" * len(ATTENUATIONS_DB),
    ]
    sources = sorted({_group(c) for c in clips})
    for src in sources:
        cells = []
        for atten in ATTENUATIONS_DB:
            sel = [(c, p) for c, a, _, p in rows if a == atten and _group(c) == src]
            if sel[0][0].truth is None:
                cells.append(f"{sum(p is not None for _, p in sel)}/{len(sel)} FA")
            else:
                cells.append(f"{sum(p == c.truth for c, p in sel)}/{len(sel)}")
        by_level.append(f"| {src} | " + " | ".join(cells) + " |")
    # For the picture: recall per class and level, false triggers per non-emergency source.
    report["recall_by_class_and_level"] = {
        cls: {
            f"{atten:.0f}": _rate(
                [p == cls for c, a, _, p in rows if a == atten and c.truth == cls]
            )
            for atten in ATTENUATIONS_DB
        }
        for cls in CLASS_NAMES
    }
    report["false_triggers_by_source"] = {
        src: _rate([p is not None for c, _, _, p in rows if c.truth is None and _group(c) == src])
        for src in sources
        if any(c.truth is None and _group(c) == src for c in clips)
    }
    stream = background_stream(seconds_of_background, [c for c in real if c.truth is None], 11)
    fa_rate, fa_count = false_alarms_per_hour(bank, stream)
    report["false_alarms_per_hour"] = round(fa_rate, 3)
    timings = measure(50, cnn=time_cnn)
    report["ms_per_window"] = {k: round(v, 3) for k, v in timings.items()}
    lines = table + by_level
    lines.append("")
    lines.append(
        f"False alarms: {fa_count} in {seconds_of_background:.0f} s of non-emergency audio "
        f"({fa_rate:.2f} per hour); ms per 4 s window: "
        + ", ".join(f"{k} {v:.2f}" for k, v in timings.items())
    )
    lines += [f"Note: {n}" for n in notes]
    return report, "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import sys

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--synthetic" not in argv:
        from sim_backend.bench import eval_heldout

        return eval_heldout.main(argv)
    argv.remove("--synthetic")
    parser = argparse.ArgumentParser(
        prog="home-emergency eval audio --synthetic", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--out", type=Path, help="write DIR/audio_eval.json")
    parser.add_argument(
        "--seconds-of-background",
        type=float,
        default=1800.0,
        help="length of the non-emergency stream for false alarms per hour",
    )
    parser.add_argument("--seeds", type=int, default=5, help="renderings per source kind")
    parser.add_argument("--no-cnn", action="store_true", help="skip timing the CNN backend")
    parser.add_argument(
        "--rendered-only", action="store_true", help="leave out espeak-ng and recorded sounds"
    )
    args = parser.parse_args(argv)
    if args.seconds_of_background < WINDOW_S:
        parser.error(f"--seconds-of-background must be at least {WINDOW_S:.0f}")
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    report, table = evaluate(
        args.seconds_of_background, args.seeds, not args.no_cnn, not args.rendered_only
    )
    print(table)
    if args.out is not None:
        from interfaces.files import atomic_write_text

        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / "audio_eval.json", json.dumps(report, indent=2) + "\n")
        print(f"picture: {plot_report(report, args.out / 'audio_eval.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

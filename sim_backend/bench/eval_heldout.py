"""``home-emergency eval audio``: the robot's listening path on recordings it never saw.

    home-emergency eval audio [--data DIR] [--out DIR] [--backend learned|detectors]
                              [--negative-minutes M] [--per-cell N] [--quick]

Everything comes from the corpus's *test* packages (split by package: no voice,
composer or game in them was heard in training or validation), plus test-seeded
synthetic alarms and espeak-ng calls for help in voices held out of training:

- positives, per class x SNR (0, 10, 20 dB) x room (dry, RT60 0.2-1.2 s): the
  sound through the room, at 2.5 s into a 7 s stretch of a real background
  (speech, music, everyday sound), heard as the robot does: 4 s windows at a
  1 s hop through the classifier and the trigger rules of ``config/triggers.yaml``.
  Found = the right emergency class triggered in one of the 4 windows;
- negatives: at least 2 hours of everyday audio (speech, music, household and
  game sounds of the test packages, calm espeak-ng speech), streamed the same way:
  false triggers per hour per class and per source package;
- the cost of the always-on path (classifier, keyword gate, trigger rules) per
  window on one core.

Writes ``audio_eval.json``, ``audio_eval.md``, ``recall_heatmap.png`` and
``false_triggers.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from perception.classifier import ClassifierSettings, SoundClassifier, load_classifier
from perception.triggers import TriggerRules, TriggerSettings
from sim_backend.bench import audio_corpus as corpus
from sim_backend.bench import audio_synth as synth
from sim_backend.bench import train_audio as ta

RATE = 16000
WIN = 4 * RATE
F32 = NDArray[np.float32]
SNRS = (0.0, 10.0, 20.0)
RT60S = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
# Evaluated class -> the emergency class it must trigger.
TARGET = {
    "impact": "fall",
    "scream": "distress",
    "call_for_help": "distress",
    "smoke_alarm": "fire",
    "co_alarm": "fire",
    "glass": None,  # reported, not an emergency on its own
}
TEST_VOICES = ("en+f5", "en+m1", "en-gb", "en+f1", "en+m4")
HELP_CALLS = ("help", "help me", "somebody help me", "call an ambulance", "I've fallen")
CALM = (
    "I am going to the shop, do you need anything",
    "the kettle has boiled",
    "have you seen my glasses anywhere",
    "the film starts at eight thirty",
    "we should paint the hallway this summer",
    "your sister phoned this afternoon",
    "put the plates in the dishwasher please",
    "it is going to rain tomorrow",
)


def trigger_settings() -> TriggerSettings:
    """``config/triggers.yaml`` of this checkout (the robot's own rules)."""
    import yaml

    path = Path(__file__).resolve().parents[2] / "config" / "triggers.yaml"
    if not path.is_file():
        return TriggerSettings()
    return TriggerSettings.from_dict(yaml.safe_load(path.read_text()).get("triggers"))


def _stream_triggers(
    clf: SoundClassifier, rules: TriggerRules, audio: F32, t0: float
) -> list[tuple[float, str, str]]:
    """(time, class, label) of every trigger over a stream at a 1 s hop."""
    out: list[tuple[float, str, str]] = []
    for s in range(0, max(1, audio.size - WIN + 1), RATE):
        labels = clf.classify(audio[s : s + WIN, None], RATE)
        m = rules.match(labels, t0 + (s + WIN) / RATE)
        if m is not None:
            out.append((t0 + (s + WIN) / RATE, m[0], m[1]))
    return out


def _positive_clip(cls: str, pools: ta.Pools, rng: np.random.Generator, i: int) -> tuple[F32, str]:
    if cls == "smoke_alarm":
        while True:
            x, ok = synth.alarm("smoke", rng, 5.0)
            if ok:
                return x, "synthetic T3"
    if cls == "co_alarm":
        # Start at a T4 cycle's first pulse so the windows hold its pulses.
        while True:
            x, ok = synth.alarm("co", rng, 5.0)
            if ok:
                s = int(np.flatnonzero(np.abs(x) > 0.01)[0])
                return x[s : s + int(4.5 * RATE)], "synthetic T4"
    if cls == "call_for_help":
        voice = TEST_VOICES[i % len(TEST_VOICES)]
        text = HELP_CALLS[(i // len(TEST_VOICES)) % len(HELP_CALLS)]
        shouted = i % 2 == 1
        said = synth.espeak(
            text + ("!" if shouted else ""),
            voice,
            80 if shouted else 45,
            170,
            200 if shouted else 100,
        )
        if said is None:
            raise RuntimeError("espeak-ng is needed for the calls for help")
        return said, "espeak-ng " + ("shouted" if shouted else "calm")
    lst = pools.clips[cls]
    j = i % len(lst)
    return lst[j], pools.sources[cls][j]


def positives(
    clf: SoundClassifier,
    settings: TriggerSettings,
    pools: ta.Pools,
    per_cell: int,
    seed: int,
    classes: tuple[str, ...],
    rt60s: tuple[float, ...],
    snrs: tuple[float, ...],
) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    rooms = {rt: [synth.room_response(rng, rt) for _ in range(4)] for rt in rt60s if rt > 0}
    rows: list[dict[str, Any]] = []
    jobs = [
        (c, rt, snr, i)
        for c in classes
        for rt in rt60s
        for snr in snrs
        for i in range(per_cell if c not in pools.clips else min(per_cell, len(pools.clips[c])))
    ]
    for cls, rt, snr, i in tqdm(jobs, desc="positives", unit="event", mininterval=1.0):
        x, source = _positive_clip(cls, pools, rng, i + int(rng.integers(0, 1000)))
        x = x[: int(4.5 * RATE)]
        if rt > 0:
            h = rooms[rt][int(rng.integers(len(rooms[rt])))]
            x = synth.reverberate(np.concatenate([x, np.zeros(h.size, np.float32)]), h)
            x = x[: int(4.5 * RATE)]
        n = 7 * RATE
        bg_cls = str(rng.choice(ta.BACKGROUND_CLASSES, p=[0.4, 0.3, 0.3]))
        bg = ta._fill(pools, bg_cls, rng, n)
        start = int(2.5 * RATE) if cls not in ("smoke_alarm", "co_alarm") else int(1.0 * RATE)
        fg = np.zeros(n, np.float32)
        seg = x[: n - start]
        fg[start : start + seg.size] = seg
        gain = ta._active_rms(seg) / ta._rms(bg) / 10 ** (snr / 20)
        audio = fg + bg * np.float32(gain)
        audio *= np.float32(10 ** (rng.uniform(-30, -6) / 20) / (np.max(np.abs(audio)) + 1e-9))
        rules = TriggerRules(settings)
        trig = _stream_triggers(clf, rules, audio, 0.0)
        want = TARGET[cls]
        fired = {c for _, c, _ in trig}
        rows.append(
            {
                "class": cls,
                "rt60": rt,
                "snr": snr,
                "source": source,
                "found": (want in fired) if want else None,
                "triggered": sorted(fired),
            }
        )
    return rows


def negative_streams(
    pools_by_pkg: dict[str, ta.Pools], minutes: float, seed: int
) -> dict[str, F32]:
    """Everyday audio per source: each test package's negatives, and calm espeak speech."""
    rng = np.random.default_rng(seed)
    per = minutes * 60 / max(1, len(pools_by_pkg))
    out = {}
    for name, pools in pools_by_pkg.items():
        have = sum(sum(c.size for c in pools.clips.get(k, [])) for k in ta.BACKGROUND_CLASSES)
        secs = min(per * 1.6, have / RATE) if name != "espeak-ng" else per
        secs = max(secs, min(per, 60.0))
        out[name] = ta.everyday_stream(pools, secs, rng)
    return out


def evaluate(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    settings = trigger_settings()
    from perception.keywords import DEFAULT_PHRASES

    phrases = () if args.no_keywords else DEFAULT_PHRASES
    clf = load_classifier(ClassifierSettings(backend=args.backend, keywords=phrases))
    corpus.fetch(args.data, [p for p, s in corpus.PACKAGES.items() if s == "test"], tqdm.write)
    recs = corpus.scan(args.data)
    test = ta.Pools()
    by_pkg: dict[str, ta.Pools] = {}
    for pkg, split in sorted(corpus.PACKAGES.items()):
        if split != "test":
            continue
        pa = corpus.load_package(args.data, pkg, recs, 180.0)
        own = ta.Pools()
        for clip, lab in zip(pa.clips, pa.labels, strict=True):
            if clip.size >= int(0.1 * RATE):
                test.add(lab, clip, pkg)
                if lab in ta.BACKGROUND_CLASSES:
                    own.add(lab, clip, pkg)
        if own.clips:
            by_pkg[pkg] = own
    calm = ta.Pools()
    for i in range(24):
        x = synth.espeak(CALM[i % len(CALM)], TEST_VOICES[i % len(TEST_VOICES)], 40 + i, 160)
        if x is not None:
            calm.add("speech", x, "espeak-ng")
    if calm.clips:
        by_pkg["espeak-ng"] = calm
    classes = ("impact", "scream", "call_for_help", "smoke_alarm", "co_alarm", "glass")
    rt60s = RT60S if not args.quick else (0.0, 0.6)
    snrs = SNRS if not args.quick else (10.0,)
    rows = positives(clf, settings, test, args.per_cell, args.seed, classes, rt60s, snrs)
    streams = negative_streams(by_pkg, args.negative_minutes, args.seed + 1)
    fa: dict[str, dict[str, int]] = {}
    hours: dict[str, float] = {}
    for name, audio in tqdm(streams.items(), desc="negatives", unit="source"):
        rules = TriggerRules(settings)
        trig = _stream_triggers(clf, rules, audio, 0.0)
        counts: dict[str, int] = defaultdict(int)
        for _, c, _ in trig:
            counts[c] += 1
        fa[name] = dict(counts)
        hours[name] = audio.size / RATE / 3600
    ms = _cost(clf, settings, streams)
    return _report(rows, fa, hours, ms, args, clf.name)


def _cost(clf: SoundClassifier, settings: TriggerSettings, streams: dict[str, F32]) -> float:
    audio = next(iter(streams.values()))
    rules = TriggerRules(settings)
    n = min(60, max(1, (audio.size - WIN) // RATE))
    t = time.process_time()
    for k in range(n):
        labels = clf.classify(audio[k * RATE : k * RATE + WIN, None], RATE)
        rules.match(labels, float(k))
    return (time.process_time() - t) / n * 1000.0


def _recall(rows: list[dict[str, Any]], **sel: Any) -> tuple[int, int]:
    pick = [r for r in rows if all(r[k] == v for k, v in sel.items()) and r["found"] is not None]
    return sum(bool(r["found"]) for r in pick), len(pick)


def _report(
    rows: list[dict[str, Any]],
    fa: dict[str, dict[str, int]],
    hours: dict[str, float],
    ms: float,
    args: argparse.Namespace,
    name: str,
) -> tuple[dict[str, Any], str]:
    total_h = sum(hours.values())
    per_class: dict[str, int] = defaultdict(int)
    for counts in fa.values():
        for c, n in counts.items():
            per_class[c] += n
    classes = sorted({r["class"] for r in rows})
    rt60s = sorted({r["rt60"] for r in rows})
    snrs = sorted({r["snr"] for r in rows})
    cells: dict[str, dict[str, float | None]] = {}
    for c in classes:
        cells[c] = {}
        for rt in rt60s:
            for snr in snrs:
                k, n = _recall(rows, **{"class": c, "rt60": rt, "snr": snr})
                cells[c][f"rt60={rt:.1f},snr={snr:.0f}"] = round(k / n, 3) if n else None
    glass_hits = [r for r in rows if r["class"] == "glass"]
    headline = {}
    for c in classes:
        sel10 = [r for r in rows if r["class"] == c and r["snr"] >= 10 and r["found"] is not None]
        if c in ("smoke_alarm", "co_alarm"):
            sel10 = [r for r in sel10 if r["rt60"] <= 0.8]
        if sel10:
            headline[c] = round(sum(bool(r["found"]) for r in sel10) / len(sel10), 3)
    report: dict[str, Any] = {
        "backend": name,
        "negative_hours": round(total_h, 3),
        "false_triggers_per_hour": {
            "fall+distress": round((per_class["fall"] + per_class["distress"]) / total_h, 3),
            "fire": round(per_class["fire"] / total_h, 3),
            **{c: round(n / total_h, 3) for c, n in per_class.items()},
        },
        "false_triggers_by_source": {s: {"hours": round(hours[s], 3), **fa[s]} for s in sorted(fa)},
        "recall_at_10dB_or_more": headline,
        "recall_cells": cells,
        "glass_triggers": {
            c: sum(c in r["triggered"] for r in glass_hits) for c in ("fall", "distress", "fire")
        },
        "ms_per_window_one_core": round(ms, 2),
        "positives": len(rows),
    }
    md = [
        f"# eval audio: backend `{name}`",
        "",
        f"Negatives: {total_h:.2f} h of everyday audio; false triggers per hour: "
        f"fall+distress {report['false_triggers_per_hour']['fall+distress']:.2f}, "
        f"fires {report['false_triggers_per_hour']['fire']:.2f}.",
        "",
        "| class | recall (SNR >= 10 dB; alarms RT60 <= 0.8 s) |",
        "|---|---|",
    ]
    md += [f"| {c} | {v:.3f} |" for c, v in headline.items()]
    md += ["", "Recall by SNR (rows) and RT60 (columns, 0 = dry):", ""]
    for c in classes:
        md += [
            f"**{c}**",
            "",
            "| SNR | " + " | ".join(f"{rt:.1f}" for rt in rt60s) + " |",
            "|---|" + "---|" * len(rt60s),
        ]
        for snr in snrs:
            vals = [cells[c][f"rt60={rt:.1f},snr={snr:.0f}"] for rt in rt60s]
            md.append(
                f"| {snr:.0f} dB | "
                + " | ".join("-" if v is None else f"{v:.2f}" for v in vals)
                + " |"
            )
        md.append("")
    md += [
        "False triggers by source:",
        "",
        "| source | hours | falls | distress | fires |",
        "|---|---|---|---|---|",
    ]
    for s in sorted(fa):
        md.append(
            f"| {s} | {hours[s]:.2f} | {fa[s].get('fall', 0)} | "
            f"{fa[s].get('distress', 0)} | {fa[s].get('fire', 0)} |"
        )
    md += ["", f"Always-on path: {ms:.1f} ms CPU per 4 s window."]
    if args.out is not None:
        _pictures(report, classes, rt60s, snrs, args.out)
    return report, "\n".join(md)


def _pictures(
    report: dict[str, Any], classes: list[str], rt60s: list[float], snrs: list[float], out: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    cols = [(rt, snr) for snr in snrs for rt in rt60s]
    grid = np.array(
        [
            [
                report["recall_cells"][c].get(f"rt60={rt:.1f},snr={snr:.0f}") or np.nan
                for rt, snr in cols
            ]
            for c in classes
        ],
        dtype=float,
    )
    fig, ax = plt.subplots(figsize=(max(6, 0.45 * len(cols) + 2), 0.5 * len(classes) + 1.8))
    im = ax.imshow(grid, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    ax.set_yticks(range(len(classes)), classes)
    ax.set_xticks(range(len(cols)), [f"{rt:.1f}\n{snr:.0f}dB" for rt, snr in cols], fontsize=7)
    ax.set_xlabel("RT60 (s) / SNR")
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            if np.isfinite(grid[i, j]):
                ax.text(
                    j,
                    i,
                    f"{grid[i, j]:.2f}",
                    ha="center",
                    va="center",
                    fontsize=6,
                    color="w" if grid[i, j] < 0.6 else "k",
                )
    fig.colorbar(im, ax=ax, label="recall")
    ax.set_title(f"Recall on held-out recordings ({report['backend']})")
    fig.tight_layout()
    fig.savefig(out / "recall_heatmap.png", dpi=120)
    plt.close(fig)
    src = report["false_triggers_by_source"]
    names = sorted(src)
    fig, ax = plt.subplots(figsize=(7, 0.4 * len(names) + 1.5))
    left = np.zeros(len(names))
    for c, colour in (("fall", "tab:orange"), ("distress", "tab:red"), ("fire", "tab:blue")):
        v = np.array([src[n].get(c, 0) / max(src[n]["hours"], 1e-9) for n in names])
        ax.barh(names, v, left=left, color=colour, label=c)
        left += v
    ax.set_xlabel("false triggers per hour")
    ax.legend()
    ax.set_title(f"False triggers on everyday audio ({report['negative_hours']:.1f} h)")
    fig.tight_layout()
    fig.savefig(out / "false_triggers.png", dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="home-emergency eval audio", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--data", type=Path, default=ta.DEFAULT_DATA)
    ap.add_argument("--out", type=Path, default=Path("out/eval-audio"))
    ap.add_argument("--backend", default="learned", choices=("learned", "detectors"))
    ap.add_argument(
        "--negative-minutes",
        type=float,
        default=125.0,
        help="minutes of everyday audio for false triggers (at least 120 for the docs)",
    )
    ap.add_argument("--per-cell", type=int, default=6, help="events per class x SNR x room")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="one SNR, two rooms (a smoke test)")
    ap.add_argument("--no-keywords", action="store_true", help="leave the keyword spotter out")
    args = ap.parse_args(argv)
    report, md = evaluate(args)
    print(md)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "audio_eval.json").write_text(json.dumps(report, indent=1) + "\n")
    (args.out / "audio_eval.md").write_text(md + "\n")
    return 0

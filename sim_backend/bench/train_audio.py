"""``home-emergency train audio``: rebuild the sound corpus and the learned model.

    home-emergency train audio [--data DIR] [--out DIR] [--examples N] [--epochs E]
                               [--seed S]

1. fetch and decode the corpus (:mod:`sim_backend.bench.audio_corpus`);
2. mix training windows: a foreground (a real recording of the class, or a
   synthetic alarm, impact, glass, shout, espeak-ng voice) at a random place in a
   4 s window, through a random room (RT60 0.1-1.2 s) with probability 0.75, into
   a real background (speech, music, everyday sound) at 0-20 dB SNR, with a noise
   floor, a random gain and a microphone's band limits;
3. fit :func:`perception.sed.build_model` (multi-label, binary cross-entropy);
4. choose each class's threshold on the validation packages: the lowest that gives
   at most ``--val-fph`` false triggers an hour (two consecutive windows, as the
   trigger rules ask) on a stream of their everyday sounds, none for the alarms, but
   never above the threshold that keeps ``--recall-floor`` of the class's validation
   events (:func:`pick_threshold`: a deaf class is worse than a few false triggers);
5. write ``sed.npz`` and ``sed.json`` (classes, thresholds, what was trained on).

Deterministic: one seed drives every draw; torch runs its deterministic kernels.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from perception import sed
from sim_backend.bench import audio_corpus as corpus
from sim_backend.bench import audio_synth as synth

RATE = 16000
WIN = 4 * RATE
F32 = NDArray[np.float32]
DEFAULT_DATA = Path.home() / ".cache" / "home-emergency" / "audio-corpus"
EVENT_CLASSES = ("impact", "glass", "smoke_alarm", "co_alarm", "scream", "shout")
BACKGROUND_CLASSES = ("speech", "music", "other")
# How often each class is the foreground of a training window.
CLASS_WEIGHTS = {
    "impact": 2.5,
    "glass": 0.8,
    "smoke_alarm": 0.8,
    "co_alarm": 0.8,
    "scream": 1.4,
    "shout": 0.8,
    "speech": 2.0,
    "music": 1.0,
    "other": 2.0,
}
HELP = (
    "help",
    "help me",
    "help, somebody help me",
    "call an ambulance",
    "I've fallen",
    "somebody help",
    "get help",
    "hey",
    "stop it",
    "watch out",
    "come here now",
    "no no no",
)
SENTENCES = (
    "the weather is nice today",
    "dinner will be ready in ten minutes",
    "I will call you back later",
    "where did you put the car keys",
    "let us watch a movie tonight",
    "the package arrived this morning",
    "could you pass me the salt please",
    "I think the train leaves at nine",
    "she said the meeting was moved to tuesday",
    "we need milk eggs and bread",
    "the children are playing in the garden",
    "turn the radio down a little",
)


@dataclass
class Pools:
    """Recordings of one split by class, plus synthetic generators."""

    clips: dict[str, list[F32]] = field(default_factory=dict)
    sources: dict[str, list[str]] = field(default_factory=dict)

    def add(self, cls: str, clip: F32, source: str) -> None:
        self.clips.setdefault(cls, []).append(clip)
        self.sources.setdefault(cls, []).append(source)

    def count(self, cls: str) -> int:
        return len(self.clips.get(cls, []))


def load_pools(data_dir: Path, split: str, log: Callable[[str], None]) -> Pools:
    recs = corpus.scan(data_dir)
    pools = Pools()
    for pkg, s in sorted(corpus.PACKAGES.items()):
        if s != split:
            continue
        pa = corpus.load_package(data_dir, pkg, recs, 180.0 if s == "test" else 45.0)
        for clip, lab in zip(pa.clips, pa.labels, strict=True):
            if clip.size >= int(0.1 * RATE):
                pools.add(lab, clip, pkg)
    log(f"{split}: " + ", ".join(f"{c} {pools.count(c)}" for c in sed.CLASSES))
    return pools


def add_voices(pools: Pools, rng: np.random.Generator, n_each: int) -> None:
    """espeak-ng speech (calm) and shouted phrases, plus the simulator's voices."""
    for i in range(n_each):
        voice = synth.VOICES[int(rng.integers(len(synth.VOICES)))]
        calm = synth.espeak(
            SENTENCES[int(rng.integers(len(SENTENCES)))],
            voice,
            int(rng.integers(20, 70)),
            int(rng.integers(130, 190)),
        )
        if calm is not None:
            pools.add("speech", calm, "espeak-ng")
        shout = synth.espeak(
            HELP[int(rng.integers(len(HELP)))] + "!",
            voice,
            int(rng.integers(75, 99)),
            int(rng.integers(150, 220)),
            200,
        )
        if shout is not None:
            # A shout is loud and strained: clip it a little.
            pools.add("shout", np.clip(shout * 1.8, -0.7, 0.7).astype(np.float32), "espeak-ng")
        if i % 2 == 0:
            pools.add("shout", synth.rendered("help_call", rng), "rendered")
            pools.add("scream", synth.rendered("scream", rng), "rendered")
            pools.add("speech", synth.rendered("speech", rng), "rendered")
            for k in ("door_slam", "dishes", "footsteps", "tv"):
                pools.add("other", synth.rendered(k, rng), "rendered")


def _crop(x: F32, n: int, rng: np.random.Generator) -> F32:
    if x.size <= n:
        return x
    s = int(rng.integers(0, x.size - n + 1))
    return x[s : s + n]


def _fill(pools: Pools, cls: str, rng: np.random.Generator, n: int = WIN) -> F32:
    """A window-long stretch of a background class: short clips are strung together."""
    out = np.zeros(0, np.float32)
    lst = pools.clips[cls]
    while out.size < n:
        c = lst[int(rng.integers(len(lst)))]
        c = _crop(c, n, rng)
        gap = np.zeros(int(rng.uniform(0.05, 0.6) * RATE), np.float32)
        out = np.concatenate([out, c, gap])
    s = int(rng.integers(0, max(1, out.size - n)))
    return out[s : s + n]


def _rms(x: F32) -> float:
    return float(np.sqrt(np.mean(x.astype(np.float64) ** 2)) + 1e-9)


def _active_rms(x: F32) -> float:
    """RMS over the 50 ms frames within 20 dB of the loudest (the sound, not its silence)."""
    f = x[: x.size // 800 * 800].reshape(-1, 800).astype(np.float64)
    if f.size == 0:
        return _rms(x)
    e = np.mean(f**2, axis=1)
    keep = e >= e.max() * 0.01
    return float(np.sqrt(np.mean(e[keep])) + 1e-9)


def foreground(
    cls: str, pools: Pools, rng: np.random.Generator, synthetic_share: float
) -> tuple[F32, str]:
    """One foreground clip of ``cls`` and the class it really is (an alarm window may
    hold no pulse: then it is "other")."""
    if cls == "smoke_alarm":
        x, ok = synth.alarm("smoke", rng)
        return x, cls if ok else "other"
    if cls == "co_alarm":
        x, ok = synth.alarm("co", rng)
        return x, cls if ok else "other"
    real = pools.count(cls) > 0
    if cls == "impact" and (not real or rng.random() < synthetic_share):
        return synth.impact(rng), cls
    if cls == "glass" and (not real or rng.random() < synthetic_share):
        return synth.glass(rng), cls
    if cls in ("speech",) and rng.random() < 0.7:
        return _fill(pools, cls, rng), cls
    lst = pools.clips[cls]
    return lst[int(rng.integers(len(lst)))], cls


def mix_window(
    cls: str,
    pools: Pools,
    rirs: list[F32],
    rng: np.random.Generator,
    snr_db: float | None = None,
    rir: F32 | None = None,
    synthetic_share: float = 0.5,
) -> tuple[F32, dict[str, float]]:
    """One augmented 4 s training window of ``cls`` and its (soft) labels."""
    fg, truth = foreground(cls, pools, rng, synthetic_share)
    if fg.size > WIN:
        fg = _crop(fg, WIN, rng)
    if rir is None and rirs and rng.random() < 0.75:
        rir = rirs[int(rng.integers(len(rirs)))]
    if rir is not None:
        fg = synth.reverberate(np.concatenate([fg, np.zeros(rir.size, np.float32)]), rir)
        fg = fg[: min(fg.size, WIN)]
    win = np.zeros(WIN, np.float32)
    # Events may start anywhere, even near the end (the next window hears the rest).
    start = int(rng.integers(0, max(1, WIN - min(fg.size, int(0.3 * RATE)))))
    if fg.size >= WIN:
        start = 0
    seg = fg[: WIN - start]
    win[start : start + seg.size] = seg
    labels = {truth: 1.0}
    if rng.random() < 0.85:
        bg_cls = str(rng.choice(BACKGROUND_CLASSES, p=[0.4, 0.3, 0.3]))
        if pools.count(bg_cls):
            bg = _fill(pools, bg_cls, rng)
            snr = rng.uniform(0, 20) if snr_db is None else snr_db
            if truth in BACKGROUND_CLASSES:
                snr = rng.uniform(-5, 20)
            gain = _active_rms(seg) / _rms(bg) / 10 ** (snr / 20)
            win = win + bg * np.float32(gain)
            if bg_cls != "other":
                labels[bg_cls] = max(labels.get(bg_cls, 0.0), 1.0 if snr < 10 else 0.7)
    # A noise floor 30-70 dB under the window.
    peak = float(np.max(np.abs(win))) + 1e-9
    win = win + (rng.standard_normal(WIN) * peak * 10 ** (-rng.uniform(30, 70) / 20)).astype(
        np.float32
    )
    if rng.random() < 0.5:
        win = synth.band_limit(win, rng)
    win *= np.float32(10 ** (rng.uniform(-40, -1) / 20) / (float(np.max(np.abs(win))) + 1e-9))
    if truth != "other" and "other" in labels and len(labels) > 1:
        labels.pop("other")
    return win, labels


_CHUNK = 250
_SHARED: dict[str, object] = {}


def _mix_chunk(job: tuple[int, int, int]) -> tuple[NDArray[np.float16], NDArray[np.float32]]:
    """Windows ``[lo, hi)`` of a set, drawn from a generator seeded by (seed, chunk):
    the same set whatever the number of workers."""
    seed, chunk, n = job
    pools: Pools = _SHARED["pools"]  # type: ignore[assignment]
    rirs: list[F32] = _SHARED["rirs"]  # type: ignore[assignment]
    classes: list[str] = _SHARED["classes"]  # type: ignore[assignment]
    w: NDArray[np.float64] = _SHARED["weights"]  # type: ignore[assignment]
    rng = np.random.default_rng([seed, chunk])
    X = np.zeros((n, 2, 64, sed.FRAMES), np.float16)
    Y = np.zeros((n, len(sed.CLASSES)), np.float32)
    idx = {c: i for i, c in enumerate(sed.CLASSES)}
    for i in range(n):
        cls = str(rng.choice(classes, p=w))
        win, labels = mix_window(cls, pools, rirs, rng)
        X[i] = sed.features(win.astype(np.float64))
        for c, v in labels.items():
            Y[i, idx[c]] = v
    return X, Y


def make_set(
    n: int, pools: Pools, rirs: list[F32], seed: int, desc: str, workers: int = 2
) -> tuple[NDArray[np.float16], NDArray[np.float32]]:
    """``n`` augmented windows (features and labels), mixed by ``workers`` processes."""
    import multiprocessing as mp

    classes = [
        c
        for c in sed.CLASSES
        if c in CLASS_WEIGHTS
        and (pools.count(c) or c in ("smoke_alarm", "co_alarm", "impact", "glass"))
    ]
    w = np.array([CLASS_WEIGHTS[c] for c in classes])
    _SHARED.update(pools=pools, rirs=rirs, classes=classes, weights=w / w.sum())
    jobs = [(seed, k, min(_CHUNK, n - lo)) for k, lo in enumerate(range(0, n, _CHUNK))]
    parts: list[tuple[NDArray[np.float16], NDArray[np.float32]]] = []
    bar = tqdm(total=n, desc=desc, unit="win", mininterval=1.0)
    if workers > 1:
        # fork: the workers share the decoded corpus instead of pickling it.
        with mp.get_context("fork").Pool(workers) as pool:
            for part in pool.imap(_mix_chunk, jobs):
                parts.append(part)
                bar.update(len(part[0]))
    else:
        for job in jobs:
            parts.append(_mix_chunk(job))
            bar.update(job[2])
    bar.close()
    return np.concatenate([x for x, _ in parts]), np.concatenate([y for _, y in parts])


def room_bank(n: int, rng: np.random.Generator, lo: float = 0.1, hi: float = 1.2) -> list[F32]:
    return [synth.room_response(rng, float(rng.uniform(lo, hi))) for _ in range(n)]


def fit(
    X: NDArray[np.float16], Y: NDArray[np.float32], epochs: int, seed: int, batch: int = 64
) -> object:
    import torch

    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    model = sed.build_model(len(sed.CLASSES))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=1e-3)
    steps = epochs * ((len(X) + batch - 1) // batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=steps)
    lossf = torch.nn.BCEWithLogitsLoss()
    g = np.random.default_rng(seed + 1)
    bar = tqdm(total=steps, desc="train", unit="batch", mininterval=1.0)
    for _ in range(epochs):
        model.train()
        order = g.permutation(len(X))
        for b in range(0, len(X), batch):
            ix = order[b : b + batch]
            xb = torch.from_numpy(X[ix].astype(np.float32))
            # SpecAugment-style: shift in time and mask a band, both cheap.
            shift = int(g.integers(-40, 41))
            xb = torch.roll(xb, shift, dims=3)
            f0 = int(g.integers(0, 56))
            xb[:, :, f0 : f0 + int(g.integers(0, 9)), :] = 0.0
            yb = torch.from_numpy(Y[ix])
            loss = lossf(model(xb), yb)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            bar.update(1)
            bar.set_postfix(loss=f"{loss.item():.3f}", refresh=False)
    bar.close()
    model.eval()
    return model


def predict(model: object, X: NDArray[np.float16], batch: int = 128) -> NDArray[np.float64]:
    import torch

    out = []
    with torch.inference_mode():
        for b in range(0, len(X), batch):
            xb = torch.from_numpy(X[b : b + batch].astype(np.float32))
            out.append(torch.sigmoid(model(xb)).numpy())  # type: ignore[operator]
    return np.concatenate(out).astype(np.float64)


def stream_windows(audio: F32, hop: int = RATE) -> NDArray[np.float16]:
    starts = range(0, max(1, audio.size - WIN + 1), hop)
    return np.stack([sed.features(audio[s : s + WIN].astype(np.float64)) for s in starts]).astype(
        np.float16
    )


def _place(win: F32, x: F32, rng: np.random.Generator) -> F32:
    """``x`` added at a random place in the window, about as loud as the window's peak."""
    x = x[:WIN]
    start = int(rng.integers(0, WIN - x.size + 1))
    out = win.copy()
    peak = float(np.max(np.abs(win))) + 1e-9
    out[start : start + x.size] += x * np.float32(peak / (float(np.max(np.abs(x))) + 1e-9))
    return out


def everyday_stream(pools: Pools, seconds: float, rng: np.random.Generator) -> F32:
    """Negative audio as a household hears it: speech, music and everyday sounds in turn,
    through rooms, over a quiet noise floor."""
    parts: list[F32] = []
    total = 0
    rirs = room_bank(8, rng)
    while total < seconds * RATE:
        cls = str(rng.choice(BACKGROUND_CLASSES, p=[0.45, 0.3, 0.25]))
        if not pools.count(cls):
            continue
        x = _fill(pools, cls, rng, int(rng.uniform(4, 20) * RATE))
        if rng.random() < 0.6:
            x = synth.reverberate(x, rirs[int(rng.integers(len(rirs)))])
        x = x / (float(np.max(np.abs(x))) + 1e-9) * np.float32(10 ** (rng.uniform(-30, -3) / 20))
        parts.append(x.astype(np.float32))
        total += x.size
    s = np.concatenate(parts)
    return (s + rng.standard_normal(s.size).astype(np.float32) * 1e-4).astype(np.float32)


def triggers_per_hour(
    p: NDArray[np.float64], thr: float, min_windows: int = 2, debounce: int = 5
) -> float:
    """Triggers an hour of a 1 s-hop score track under the consecutive-window rule."""
    run = 0
    last = -(10**9)
    n = 0
    for i, v in enumerate(p):
        run = run + 1 if v >= thr else 0
        if run >= min_windows and i - last > debounce:
            n += 1
            last = i
    return n / (len(p) / 3600.0)


LOWEST_THRESHOLD = 0.3
# "A few false triggers" an hour on validation that the recall floor may cost, no more.
MAX_FLOOR_FPH = 3.0


def pick_threshold(
    negatives: NDArray[np.float64],
    positives: NDArray[np.float64],
    fph: float,
    recall_floor: float,
    max_fph: float = MAX_FLOOR_FPH,
) -> float:
    """One class's threshold from validation scores: the lowest (>= 0.5) giving at most
    ``fph`` false triggers an hour on the negative score track (1 s hop, two windows),
    capped at the highest that still finds ``recall_floor`` of the positive events
    (their window's score), so the false-trigger target never makes the class deaf;
    the cap goes no lower than :data:`LOWEST_THRESHOLD` nor than the lowest threshold
    giving at most ``max_fph`` false triggers an hour."""
    cands = np.unique(
        np.concatenate(
            [
                np.quantile(negatives, [0.99, 0.999, 1.0]) if negatives.size else [],
                np.linspace(LOWEST_THRESHOLD, 0.995, 140),
            ]
        )
    )
    cands = cands[(cands >= LOWEST_THRESHOLD) & (cands <= 0.995)]

    def lowest(target: float, lo: float) -> float:
        for t in cands:
            if t >= lo and triggers_per_hour(negatives, float(t)) <= target:
                return float(t)
        return 0.995

    chosen = lowest(fph, 0.5)
    if positives.size and recall_floor > 0:
        # The score that the recall_floor share of events reaches or beats.
        cap = float(np.quantile(positives, 1.0 - recall_floor, method="lower"))
        chosen = min(chosen, max(cap, lowest(max_fph, LOWEST_THRESHOLD)))
    return chosen


def choose_thresholds(
    model: object,
    pools: Pools,
    rirs: list[F32],
    rng: np.random.Generator,
    seconds: float,
    fph: float,
    log: Callable[[str], None],
    recall_floor: float = 0.0,
) -> tuple[dict[str, float], dict[str, object]]:
    """Per-class thresholds on the validation split (see the module docstring)."""
    neg = everyday_stream(pools, seconds, rng)
    pn = predict(model, stream_windows(neg))
    # Positives: each event as a 7 s stream (4 windows at 1 s hop), 0-20 dB SNR.
    idx = {c: i for i, c in enumerate(sed.CLASSES)}
    pos: dict[str, NDArray[np.float64]] = {}
    for cls in EVENT_CLASSES:
        if not (pools.count(cls) or cls in ("smoke_alarm", "co_alarm", "impact", "glass")):
            continue
        best = []
        for _ in range(60):
            win, labels = mix_window(cls, pools, rirs, rng, synthetic_share=0.3)
            if cls not in labels:
                continue
            best.append(
                float(
                    predict(model, sed.features(win.astype(np.float64))[None].astype(np.float16))[
                        0, idx[cls]
                    ]
                )
            )
        if cls == "impact":
            # The simulator's rendered person falls must be heard (`make demo`).
            for _ in range(20):
                fall = synth.rendered("person_fall", rng)
                win, _ = mix_window("other", pools, rirs, rng)
                win = _place(win, fall, rng)
                best.append(
                    float(
                        predict(
                            model, sed.features(win.astype(np.float64))[None].astype(np.float16)
                        )[0, idx[cls]]
                    )
                )
        pos[cls] = np.array(best)
    thresholds: dict[str, float] = {}
    report: dict[str, object] = {"val_negative_hours": round(len(pn) / 3600.0, 2)}
    for cls in sed.CLASSES:
        c = idx[cls]
        if cls in BACKGROUND_CLASSES:
            thresholds[cls] = 0.5
            continue
        # Alarms: none at all on everyday sound.
        target = 0.0 if cls in ("smoke_alarm", "co_alarm") else fph
        floor = recall_floor if cls not in ("smoke_alarm", "co_alarm") else 0.0
        chosen = pick_threshold(pn[:, c], pos.get(cls, np.zeros(0)), target, floor)
        thresholds[cls] = round(chosen, 4)
        rec = float(np.mean(pos[cls] >= chosen)) if cls in pos and pos[cls].size else None
        report[cls] = {
            "threshold": thresholds[cls],
            "val_window_recall": rec,
            "val_fph": round(triggers_per_hour(pn[:, c], chosen), 2),
        }
        log(
            f"  {cls:12s} threshold {chosen:.3f}  val recall (one window) "
            f"{'-' if rec is None else f'{rec:.2f}'}"
        )
    return thresholds, report


def validation_pools(data_dir: Path, seed: int, log: Callable[[str], None]) -> Pools:
    val = load_pools(data_dir, "val", log)
    add_voices(val, np.random.default_rng(seed + 100), 20)
    return val


def _validation_thresholds(model: Any, args: argparse.Namespace, log: Any) -> Any:
    """Per-class thresholds streamed over the validation packages (own seeds, so the
    result does not depend on what ran before)."""
    val = validation_pools(args.data, args.seed, log)
    rirs_val = room_bank(40, np.random.default_rng(args.seed + 200))
    log("thresholds on the validation packages:")
    return choose_thresholds(
        model,
        val,
        rirs_val,
        np.random.default_rng(args.seed + 300),
        args.val_seconds,
        args.val_fph,
        log,
        args.recall_floor,
    )


def rethreshold(args: argparse.Namespace, log: Callable[[str], None]) -> int:
    """``--thresholds-only``: the weights in ``--out`` (the shipped model by default)
    with thresholds chosen again on the validation split; ``sed.json`` is rewritten."""
    import torch

    weights = args.out / "sed.npz"
    meta = sed.SedMetadata.read(args.out / "sed.json")
    model = sed.build_model(len(meta.classes))
    state = {k: torch.from_numpy(v) for k, v in sed.load_weights(weights).items()}
    model.load_state_dict(state, strict=False)  # num_batches_tracked is not saved
    model.eval()
    corpus.fetch(args.data, [p for p, s in corpus.PACKAGES.items() if s == "val"], log)
    thresholds, report = _validation_thresholds(model, args, log)
    info = {
        **meta.info,
        "validation": report,
        "recall_floor": args.recall_floor,
        "val_fph": args.val_fph,
        "thresholds_rechosen": "train audio --thresholds-only",
    }
    sed.SedMetadata(meta.classes, thresholds, info).write(args.out / "sed.json")
    log(f"wrote {args.out / 'sed.json'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="home-emergency train audio",
        description="rebuild the audio corpus and the learned model",
    )
    ap.add_argument(
        "--data",
        type=Path,
        default=DEFAULT_DATA,
        help="where packages are downloaded, unpacked and decoded",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=sed.MODEL_DIR,
        help="where sed.npz and sed.json are written (default: the shipped model)",
    )
    ap.add_argument("--examples", type=int, default=6000, help="training windows")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--val-seconds",
        type=float,
        default=3600.0,
        help="seconds of everyday validation audio for the thresholds",
    )
    ap.add_argument(
        "--val-fph",
        type=float,
        default=0.5,
        help="false triggers an hour allowed on validation, per class",
    )
    ap.add_argument(
        "--recall-floor",
        type=float,
        default=0.7,
        help="share of validation events a threshold must keep (impact, glass, scream, shout)",
    )
    ap.add_argument(
        "--thresholds-only",
        action="store_true",
        help="keep the weights in --out (or the shipped ones) and choose the thresholds again",
    )
    ap.add_argument("--threads", type=int, default=2, help="torch threads")
    ap.add_argument("--workers", type=int, default=2, help="processes mixing the windows")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    t0 = time.monotonic()

    def log(line: str) -> None:
        tqdm.write(line)

    if args.thresholds_only:
        return rethreshold(args, log)
    log(f"corpus in {args.data}: fetching {len(corpus.PACKAGES)} Debian packages")
    corpus.fetch(args.data, corpus.PACKAGES, log)
    rng = np.random.default_rng(args.seed)
    train = load_pools(args.data, "train", log)
    add_voices(train, rng, 60)
    rirs_train = room_bank(160, rng)
    X, Y = make_set(args.examples, train, rirs_train, args.seed, "mix train", args.workers)
    model = fit(X, Y, args.epochs, args.seed)
    del X, Y
    thresholds, report = _validation_thresholds(model, args, log)
    args.out.mkdir(parents=True, exist_ok=True)
    sed.save_weights(model.state_dict(), args.out / "sed.npz")  # type: ignore[attr-defined]
    info = {
        "seed": args.seed,
        "examples": args.examples,
        "epochs": args.epochs,
        "recall_floor": args.recall_floor,
        "val_fph": args.val_fph,
        "train_packages": sorted(p for p, s in corpus.PACKAGES.items() if s == "train"),
        "val_packages": sorted(p for p, s in corpus.PACKAGES.items() if s == "val"),
        "test_packages": sorted(p for p, s in corpus.PACKAGES.items() if s == "test"),
        "validation": report,
        "train_seconds": round(time.monotonic() - t0, 1),
    }
    sed.SedMetadata(sed.CLASSES, thresholds, info).write(args.out / "sed.json")
    size = (args.out / "sed.npz").stat().st_size
    log(
        f"wrote {args.out / 'sed.npz'} ({size / 1e6:.2f} MB) and sed.json in "
        f"{time.monotonic() - t0:.0f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

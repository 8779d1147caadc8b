"""Classifier cost: ms per 4 s window and % of one core at a 1 s hop.

    python -m sim_backend.bench.audio_cost [--repeats 50] [--skip-cnn]

The CNN runs with random weights (its labels mean nothing; its cost is what counts)
and one torch thread, so the figure is for one core.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from perception.classifier import SoundClassifier
from perception.detectors import LABELS, DetectorBank
from sim_backend.sound_sources import SOURCE_KINDS, mix_at, noise_floor, render_source

RATE = 16000
HOP_S = 1.0


def bench_windows(seed: int = 0) -> list[NDArray[np.float32]]:
    """One 4 s window per source kind, in -50 dBFS noise."""
    rng = np.random.default_rng(seed)
    out = []
    for kind in SOURCE_KINDS:
        bg = noise_floor(RATE, 4.0, -50.0, rng)
        src = render_source(kind, RATE, rng, duration=4.0)
        out.append(mix_at(bg, src, 0, -10.0)[:, None])
    return out


def time_classifier(
    clf: SoundClassifier, windows: list[NDArray[np.float32]], repeats: int
) -> float:
    """Median ms per window over ``repeats`` passes (one warm-up pass first)."""
    for w in windows:
        clf.classify(w, RATE)
    per_call = []
    for i in range(repeats):
        w = windows[i % len(windows)]
        t0 = time.perf_counter()
        clf.classify(w, RATE)
        per_call.append((time.perf_counter() - t0) * 1000.0)
    return float(np.median(per_call))


def measure(repeats: int = 50, cnn: bool = True) -> dict[str, float]:
    """ms per window for each available backend."""
    windows = bench_windows()
    results = {"detectors": time_classifier(DetectorBank(), windows, repeats)}
    if cnn:
        try:
            import torch
        except ImportError:
            return results
        from perception.cnn import TorchCnnClassifier, save_checkpoint

        torch.set_num_threads(1)
        with tempfile.TemporaryDirectory() as tmp:
            ckpt, labels = Path(tmp) / "cnn.pt", Path(tmp) / "labels.txt"
            save_checkpoint(ckpt, labels, LABELS)
            results["cnn"] = time_classifier(TorchCnnClassifier(ckpt, labels), windows, repeats)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=50, help="timed calls per backend")
    parser.add_argument("--skip-cnn", action="store_true", help="time the detector bank only")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    results = measure(args.repeats, cnn=not args.skip_cnn)
    print(f"| backend | ms per 4 s window (median of {args.repeats}) | % of one core at 1 s hop |")
    print("|---|---|---|")
    for name, ms in results.items():
        print(f"| {name} | {ms:.2f} | {ms / (HOP_S * 1000.0) * 100.0:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The learned sound-event model: a small log-mel CNN trained by this project.

``home-emergency train audio`` builds a corpus from real recordings in Debian
packages plus synthetic alarms, impacts and voices, trains this model in torch and
writes ``perception/models/sed.npz`` (weights) and ``sed.json`` (classes, per-class
thresholds chosen on a validation split, training facts). Both ship with the
project. Listening needs no torch: the forward pass runs in numpy (BatchNorm folded
into the convolutions, each convolution one matrix product).

Front end: the fixed log-mel of :mod:`perception.cnn` (16 kHz, 4 s, 64 bands,
10 ms hop) averaged to 20 ms frames, as two level-free channels: each band minus
its own median over the window (what stands out of the background: an impact, a
beep) and the whole spectrogram minus its mean (the spectral shape: a voice, a
tune). A sound heard from the next room, 20-30 dB down, looks the same as up close.

Scores are calibrated per class so that 0.5 is the threshold chosen on the
validation split: ``config/triggers.yaml`` keeps 0.5 for every class.

The T3/T4 alarm pattern of the detector bank (timing checked after bridging the
short gaps a room's notches cut) is folded into the alarm scores: a model that has
never heard one brand of sounder still hears the standard pattern.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from perception.classifier import LabelScores, check_window
from perception.cnn import RATE, log_mel

MODEL_DIR = Path(__file__).resolve().parent / "models"
WEIGHTS = MODEL_DIR / "sed.npz"
METADATA = MODEL_DIR / "sed.json"

# Class -> the AudioSet display name it reports (trigger lists use these).
CLASS_LABELS: dict[str, str] = {
    "impact": "Thump, thud",
    "glass": "Shatter",
    "smoke_alarm": "Smoke detector, smoke alarm",
    "co_alarm": "Carbon monoxide detector",
    "scream": "Screaming",
    "shout": "Shout",
    "speech": "Speech",
    "music": "Music",
    "other": "Other",
}
CLASSES: tuple[str, ...] = tuple(CLASS_LABELS)
CHANNELS: tuple[int, int, int, int] = (16, 32, 64, 128)
FRAMES = 200  # 4 s at 20 ms


def features(mono: NDArray[np.float64]) -> NDArray[np.float32]:
    """(2, 64, 200) level-free log-mel channels of 16 kHz mono samples (4 s)."""
    lm = log_mel(mono)  # (64, 398): 25 ms frames at a 10 ms hop
    if lm.shape[1] < 2 * FRAMES:
        lm = np.pad(lm, ((0, 0), (0, 2 * FRAMES - lm.shape[1])), mode="edge")
    lm = lm[:, : 2 * FRAMES].reshape(lm.shape[0], FRAMES, 2).mean(axis=2)
    rel = lm - np.median(lm, axis=1, keepdims=True)
    shape = lm - lm.mean()
    out: NDArray[np.float32] = np.stack([rel, shape]).astype(np.float32)
    return out


def _torch() -> Any:
    try:
        import torch
    except ImportError as exc:
        raise ModuleNotFoundError(
            "the 'learned' classifier backend needs torch: pip install 'home-emergency[torch]' "
            "(or set perception.classifier.backend: detectors)"
        ) from exc
    return torch


def build_model(n_classes: int = len(CLASSES)) -> Any:
    """The CNN (~99k parameters): a strided conv block and 3 more, pooled over frequency,
    then mean+max over time (a short thud counts as much as a long tone)."""
    torch = _torch()
    nn = torch.nn

    def block(cin: int, cout: int, pool: bool, stride: int = 1) -> Any:
        layers: list[Any] = [
            nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        ]
        if pool:
            layers.append(nn.MaxPool2d(2))
        return nn.Sequential(*layers)

    class SedCnn(nn.Module):  # type: ignore[misc,name-defined]
        def __init__(self) -> None:
            super().__init__()
            c = CHANNELS
            self.norm = nn.BatchNorm2d(2)
            self.features = nn.Sequential(
                # A strided first layer: the full-resolution maps were most of the cost.
                block(2, c[0], False, stride=2),
                block(c[0], c[1], True),
                block(c[1], c[2], True),
                block(c[2], c[3], False),
            )
            self.dropout = nn.Dropout(0.2)
            self.head = nn.Linear(c[3], n_classes)

        def forward(self, x: Any) -> Any:
            # x: (batch, 2, mels, frames) -> logits (batch, classes)
            h = self.features(self.norm(x)).mean(dim=2)  # over mel bands
            pooled = h.mean(dim=2) + h.amax(dim=2)  # over time: a short thud counts
            return self.head(self.dropout(pooled))

    return SedCnn()


@dataclass(frozen=True)
class SedMetadata:
    """What ``sed.json`` records next to the weights."""

    classes: tuple[str, ...]
    thresholds: dict[str, float]  # probability each class needs (chosen on validation)
    info: dict[str, Any]

    @classmethod
    def read(cls, path: Path) -> SedMetadata:
        if not path.is_file():
            raise FileNotFoundError(
                f"learned model metadata {path} not found: run `home-emergency train audio` "
                "or set perception.classifier.backend: detectors"
            )
        doc = json.loads(path.read_text(encoding="utf-8"))
        classes = tuple(doc["classes"])
        unknown = set(classes) - set(CLASS_LABELS)
        if unknown:
            raise ValueError(f"{path}: unknown classes {sorted(unknown)}")
        thr = {str(k): float(v) for k, v in doc.get("thresholds", {}).items()}
        return cls(classes, thr, dict(doc.get("info", {})))

    def write(self, path: Path) -> None:
        doc = {"classes": list(self.classes), "thresholds": self.thresholds, "info": self.info}
        path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", encoding="utf-8")


def _logit(p: float) -> float:
    p = min(max(p, 1e-6), 1 - 1e-6)
    return math.log(p / (1 - p))


def _fold(
    state: dict[str, NDArray[np.float32]], conv: str, bn: str
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """A conv (no bias) followed by an eval-mode BatchNorm as one conv with a bias."""
    w = state[conv + ".weight"].astype(np.float64)
    scale = state[bn + ".weight"] / np.sqrt(state[bn + ".running_var"] + 1e-5)
    bias = state[bn + ".bias"] - state[bn + ".running_mean"] * scale
    return (w * scale[:, None, None, None]).astype(np.float32), bias.astype(np.float32)


def _conv3(
    x: NDArray[np.float32], w: NDArray[np.float32], b: NDArray[np.float32]
) -> NDArray[np.float32]:
    """3x3 'same' convolution of (cin, h, w) as one matrix product (im2col)."""
    cin, h, wd = x.shape
    xp = np.pad(x, ((0, 0), (1, 1), (1, 1)))
    cols = np.lib.stride_tricks.sliding_window_view(xp, (3, 3), axis=(1, 2))  # cin,h,w,3,3
    cols = cols.transpose(0, 3, 4, 1, 2).reshape(cin * 9, h * wd)
    out: NDArray[np.float32] = (w.reshape(w.shape[0], -1) @ cols + b[:, None]).reshape(
        w.shape[0], h, wd
    )
    return out


def _pool2(x: NDArray[np.float32]) -> NDArray[np.float32]:
    c, h, w = x.shape
    out: NDArray[np.float32] = (
        x[:, : h // 2 * 2, : w // 2 * 2].reshape(c, h // 2, 2, w // 2, 2).max(axis=(2, 4))
    )
    return out


class NumpySed:
    """The trained network's forward pass in numpy (no torch needed to listen).

    BatchNorms are folded into the convolutions; the output equals the torch
    model's in eval mode to float32 rounding (checked by the tests)."""

    def __init__(self, state: dict[str, NDArray[np.float32]]) -> None:
        nm = state["norm.running_mean"]
        self.in_scale = (state["norm.weight"] / np.sqrt(state["norm.running_var"] + 1e-5)).astype(
            np.float32
        )
        self.in_bias = (state["norm.bias"] - nm * self.in_scale).astype(np.float32)
        self.layers = [_fold(state, f"features.{i}.0", f"features.{i}.1") for i in range(4)]
        self.head_w = state["head.weight"].astype(np.float32)
        self.head_b = state["head.bias"].astype(np.float32)

    def logits(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """(2, mels, frames) features -> (classes,) logits."""
        h = x * self.in_scale[:, None, None] + self.in_bias[:, None, None]
        for i, (w, b) in enumerate(self.layers):
            if i == 0:
                # Stride 2: the 'same' convolution at even rows and columns.
                h = np.maximum(_conv3(h.astype(np.float32), w, b)[:, ::2, ::2], 0.0)
                continue
            h = np.maximum(_conv3(np.ascontiguousarray(h, dtype=np.float32), w, b), 0.0)
            if i < 3:
                h = _pool2(h)
        t = h.mean(axis=1)  # over mel bands: (channels, frames)
        pooled = t.mean(axis=1) + t.max(axis=1)
        out: NDArray[np.float32] = self.head_w @ pooled + self.head_b
        return out


def save_weights(state: dict[str, Any], path: Path) -> None:
    """A torch state dict as a plain ``.npz`` (what :class:`LearnedClassifier` reads)."""
    arrays = {
        k: v.detach().cpu().numpy().astype(np.float32)
        for k, v in state.items()
        if v.dtype.is_floating_point
    }
    np.savez(path, **arrays)


def load_weights(path: Path) -> dict[str, NDArray[np.float32]]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


class LearnedClassifier:
    """SoundClassifier backed by the shipped (or a given) trained model; numpy only."""

    name = "learned"

    def __init__(
        self,
        weights: Path = WEIGHTS,
        metadata: Path = METADATA,
        top_k: int = 10,
        alarm_pattern: bool = True,
    ) -> None:
        self.meta = SedMetadata.read(Path(metadata))
        weights = Path(weights)
        if not weights.is_file():
            raise FileNotFoundError(
                f"learned model weights {weights} not found: run `home-emergency train audio`"
            )
        try:
            state = load_weights(weights)
            self.net = NumpySed(state)
        except (OSError, ValueError, KeyError) as exc:
            raise ValueError(f"{weights} is not a model written by `train audio`: {exc}") from exc
        if self.head_outputs != len(self.meta.classes):
            raise ValueError(
                f"{weights} has {self.head_outputs} outputs but {metadata} names "
                f"{len(self.meta.classes)} classes"
            )
        # Calibration: logit shift that puts each class's chosen threshold at 0.5.
        self._shift = np.array(
            [_logit(self.meta.thresholds.get(c, 0.5)) for c in self.meta.classes]
        )
        self.labels = [CLASS_LABELS[c] for c in self.meta.classes]
        self.top_k = top_k
        self._pattern: Any = None
        if alarm_pattern:
            from perception.detectors import DetectorBank

            self._pattern = DetectorBank()

    @property
    def head_outputs(self) -> int:
        return int(self.net.head_w.shape[0])

    def probabilities(self, mono: NDArray[np.float64]) -> NDArray[np.float64]:
        """Raw per-class sigmoid outputs (uncalibrated) for 16 kHz mono samples."""
        logits = self.net.logits(features(mono)).astype(np.float64)
        out: NDArray[np.float64] = 1.0 / (1.0 + np.exp(-logits))
        return out

    def scores(self, mono: NDArray[np.float64]) -> dict[str, float]:
        """Calibrated score (0.5 = the class's threshold) of every reported label."""
        logits = self.net.logits(features(mono)).astype(np.float64)
        cal = 1.0 / (1.0 + np.exp(-(logits - self._shift)))
        out = {label: float(s) for label, s in zip(self.labels, cal, strict=True)}
        if self._pattern is not None:
            pat = self._pattern.alarm_scores(mono)
            for label in ("Smoke detector, smoke alarm", "Carbon monoxide detector"):
                if label in out:
                    out[label] = max(out[label], pat.get(label, 0.0))
        return out

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        mono = check_window(window, rate)
        if rate != RATE:
            g = int(np.gcd(int(rate), RATE))
            mono = signal.resample_poly(mono, RATE // g, int(rate) // g)
        ranked = sorted(self.scores(mono).items(), key=lambda kv: (-kv[1], kv[0]))
        return [(label, score) for label, score in ranked[: self.top_k]]

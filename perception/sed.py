"""The learned sound-event model: a small log-mel CNN trained by this project.

``home-emergency train audio`` builds a corpus from real recordings in Debian
packages plus synthetic alarms, impacts and voices, trains this model and writes
``perception/models/sed.pt`` (weights) and ``sed.json`` (classes, per-class
thresholds chosen on a validation split, training facts). Both ship with the
project, so the ``learned`` backend works out of the box.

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
WEIGHTS = MODEL_DIR / "sed.pt"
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
    """The CNN (~99k parameters): 4 conv blocks, pooled over frequency, then mean+max in time."""
    torch = _torch()
    nn = torch.nn

    def block(cin: int, cout: int, pool: bool) -> Any:
        layers: list[Any] = [
            nn.Conv2d(cin, cout, 3, padding=1, bias=False),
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
                block(2, c[0], True), block(c[0], c[1], True), block(c[1], c[2], True),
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


class LearnedClassifier:
    """SoundClassifier backed by the shipped (or a given) trained model."""

    name = "learned"

    def __init__(
        self,
        weights: Path = WEIGHTS,
        metadata: Path = METADATA,
        top_k: int = 10,
        alarm_pattern: bool = True,
    ) -> None:
        torch = _torch()
        self._torch = torch
        self.meta = SedMetadata.read(Path(metadata))
        weights = Path(weights)
        if not weights.is_file():
            raise FileNotFoundError(
                f"learned model weights {weights} not found: run `home-emergency train audio`"
            )
        try:
            state = torch.load(weights, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises many types for a corrupt file
            raise ValueError(f"{weights} is not a torch state dict: {exc}") from exc
        model = build_model(len(self.meta.classes))
        try:
            model.load_state_dict(state)
        except RuntimeError as exc:
            raise ValueError(f"{weights} does not fit the model: {exc}") from exc
        self.model = model.eval()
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

    def probabilities(self, mono: NDArray[np.float64]) -> NDArray[np.float64]:
        """Raw per-class sigmoid outputs (uncalibrated) for 16 kHz mono samples."""
        x = self._torch.from_numpy(features(mono)).unsqueeze(0)
        with self._torch.inference_mode():
            logits = self.model(x)[0].numpy().astype(np.float64)
        out: NDArray[np.float64] = 1.0 / (1.0 + np.exp(-logits))
        return out

    def scores(self, mono: NDArray[np.float64]) -> dict[str, float]:
        """Calibrated score (0.5 = the class's threshold) of every reported label."""
        x = self._torch.from_numpy(features(mono)).unsqueeze(0)
        with self._torch.inference_mode():
            logits = self.model(x)[0].numpy().astype(np.float64)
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

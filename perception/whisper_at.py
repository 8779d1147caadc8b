"""Whisper-AT, the research's classifier (527 AudioSet labels), when it is installed.

The ``whisper_at`` package and its model weights are not shipped and cannot be
downloaded on a robot without a network; this backend is used only when both are
there. Otherwise building it raises :class:`WhisperAtUnavailable` saying what to
install and where, and the ``detectors`` backend is the fallback to configure.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from perception.classifier import LabelScores, check_window

RATE = 16000

INSTALL_HINT = (
    "the 'whisper_at' classifier backend needs the whisper-at package "
    "(pip install whisper-at) and its Whisper model weights (downloaded to "
    "~/.cache/whisper on first use; on a machine without a network copy the model "
    "file, e.g. tiny.pt, there); or set classifier.backend: detectors"
)


class WhisperAtUnavailable(ModuleNotFoundError):
    """whisper-at or its weights are missing; the message says what to install."""


class WhisperAtClassifier:
    """SoundClassifier over Whisper-AT's audio tags for the whole window."""

    name = "whisper_at"

    def __init__(self, model: str = "tiny", device: str = "cpu", top_k: int = 10) -> None:
        try:
            import whisper_at
        except ImportError as exc:
            raise WhisperAtUnavailable(INSTALL_HINT) from exc
        try:
            self._model = whisper_at.load_model(model, device=device)
        except (OSError, RuntimeError) as exc:
            raise WhisperAtUnavailable(f"{INSTALL_HINT} (loading {model!r} failed: {exc})") from exc
        self._wat = whisper_at
        self.top_k = top_k

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        mono = check_window(window, rate)
        if rate != RATE:
            g = int(np.gcd(int(rate), RATE))
            mono = signal.resample_poly(mono, RATE // g, int(rate) // g)
        result = self._model.transcribe(mono.astype(np.float32), at_time_res=10)
        tags = self._wat.parse_at_label(result, language="en", top_k=self.top_k, p_threshold=-100.0)
        return _merge(tags, self.top_k)


def _merge(tags: Any, top_k: int) -> LabelScores:
    """Best score per label over Whisper-AT's time segments, mapped into [0, 1]."""
    best: dict[str, float] = {}
    for segment in tags:
        for label, score in segment.get("audio tags", []):
            value = float(score)
            # Whisper-AT reports logits; a sigmoid maps them into [0, 1].
            prob = value if 0.0 <= value <= 1.0 else 1.0 / (1.0 + math.exp(-value))
            best[str(label)] = max(best.get(str(label), 0.0), prob)
    ranked = sorted(best.items(), key=lambda kv: (-kv[1], kv[0]))
    return ranked[:top_k]

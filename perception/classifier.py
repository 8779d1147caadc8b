"""The sound-event classifier interface and the factory that picks a backend.

A classifier turns one audio window (frames x channels, float32 in [-1, 1]) into
AudioSet display names with scores in [0, 1], best first. Four backends:

- ``detectors`` (the default until the learned model hears the simulator's falls:
  see docs/audio.md): signal-processing detectors that need no weights;
- ``learned``: the project's own sound-event model, trained by
  ``home-emergency train audio`` on real recordings; its weights ship in
  ``perception/models/`` and run in numpy;
- ``cnn``: a small log-mel CNN in torch loading a checkpoint from a configured path;
- ``whisper_at``: Whisper-AT (the research's classifier), used only when the
  ``whisper_at`` package and its weights are installed.
"""

from __future__ import annotations

from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from interfaces.validation import Document, StrictInt, StrictStr

LabelScores = list[tuple[str, float]]

BACKENDS: tuple[str, ...] = ("detectors", "learned", "cnn", "whisper_at")


@runtime_checkable
class SoundClassifier(Protocol):
    """Anything that labels an audio window with AudioSet display names."""

    name: str

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        """Scores in [0, 1] for AudioSet display names, best first."""
        ...


class ClassifierSettings(Document):
    """Which backend to load and where its files are.

    ``checkpoint`` and ``labels`` are used by the ``cnn`` backend (a torch state
    dict and a text file with one AudioSet display name per line);
    ``whisper_model`` names the Whisper-AT model size for ``whisper_at``.
    """

    backend: Literal["detectors", "learned", "cnn", "whisper_at"] = "detectors"
    """detectors (no weights) | learned (the shipped model, numpy) | cnn | whisper_at."""
    checkpoint: StrictStr = ""
    """``cnn``: the torch state dict; ``learned``: a ``sed.npz`` (its ``sed.json`` beside
    it) written by ``train audio --out``, empty for the shipped model."""
    labels: StrictStr = ""
    """``cnn``: one AudioSet display name per line."""
    device: StrictStr = Field(default="cpu", pattern=r"^(cpu|cuda(:[0-9]{1,2})?)$")
    """cpu or cuda[:N]."""
    whisper_model: StrictStr = "tiny"
    """``whisper_at``: the model size."""
    top_k: StrictInt = Field(default=10, ge=1, le=1000)
    """Labels kept per window."""
    keywords: tuple[StrictStr, ...] = Field(default=(), max_length=100)
    """Spoken calls for help spotted by pocketsphinx on speech windows ("help", "help me",
    "call an ambulance"...); empty: off."""


def check_window(window: NDArray[np.float32], rate: int) -> NDArray[np.float64]:
    """Validate a (frames, channels) window and return its mono mix-down (mean).

    A 1-D array is accepted as mono. Raises ValueError naming what is wrong.
    """
    arr = np.asarray(window)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"audio window must have shape (frames, channels), got shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"audio window is empty: shape {arr.shape}")
    if arr.shape[1] > arr.shape[0]:
        raise ValueError(
            f"audio window has more channels than frames, shape {arr.shape}: "
            "expected (frames, channels); transpose it"
        )
    if not np.issubdtype(arr.dtype, np.floating):
        raise ValueError(f"audio window must be floating point in [-1, 1], got dtype {arr.dtype}")
    if not isinstance(rate, int | np.integer) or rate < 8000:
        raise ValueError(f"sample rate must be an integer >= 8000 Hz, got {rate!r}")
    mono: NDArray[np.float64] = arr.astype(np.float64).mean(axis=1)
    if not np.all(np.isfinite(mono)):
        raise ValueError("audio window contains NaN or infinite samples")
    return mono


def load_classifier(settings: ClassifierSettings) -> SoundClassifier:
    """Build the configured backend; missing files or packages raise a clear error.

    With ``keywords`` set the backend is wrapped by the keyword spotter for spoken
    calls for help, where pocketsphinx is installed."""
    clf = _backend(settings)
    if settings.keywords:
        from perception.keywords import KeywordClassifier, spotter_or_none

        spotter = spotter_or_none(settings.keywords)
        if spotter is not None:
            return KeywordClassifier(clf, spotter)
    return clf


def _backend(settings: ClassifierSettings) -> SoundClassifier:
    if settings.backend == "learned":
        from pathlib import Path

        from perception import sed

        if settings.checkpoint:
            weights = Path(settings.checkpoint)
            return sed.LearnedClassifier(
                weights, weights.with_suffix(".json"), top_k=settings.top_k
            )
        return sed.LearnedClassifier(top_k=settings.top_k)
    if settings.backend == "detectors":
        from perception.detectors import DetectorBank

        return DetectorBank(top_k=settings.top_k)
    if settings.backend == "cnn":
        from pathlib import Path

        from perception.cnn import TorchCnnClassifier

        if not settings.checkpoint or not settings.labels:
            raise FileNotFoundError(
                "classifier.backend 'cnn' needs classifier.checkpoint (a torch state dict, "
                "see perception.cnn.save_checkpoint) and classifier.labels (one AudioSet "
                "display name per line); set both paths in the config"
            )
        return TorchCnnClassifier(
            Path(settings.checkpoint),
            Path(settings.labels),
            device=settings.device,
            top_k=settings.top_k,
        )
    from perception.whisper_at import WhisperAtClassifier

    return WhisperAtClassifier(settings.whisper_model, device=settings.device, top_k=settings.top_k)

"""The sound-event classifier interface and the factory that picks a backend.

A classifier turns one audio window (frames x channels, float32 in [-1, 1]) into
AudioSet display names with scores in [0, 1], best first. Four backends:

- ``learned``: the project's own sound-event model, trained by
  ``home-emergency train audio`` on real recordings; its weights ship in
  ``perception/models/`` (needs torch);
- ``detectors`` (the default until the learned model hears the simulator's falls:
  see docs/audio.md): signal-processing detectors that need no weights;
- ``cnn``: a small log-mel CNN in torch loading a checkpoint from a configured path;
- ``whisper_at``: Whisper-AT (the research's classifier), used only when the
  ``whisper_at`` package and its weights are installed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

LabelScores = list[tuple[str, float]]

BACKENDS: tuple[str, ...] = ("learned", "detectors", "cnn", "whisper_at")


@runtime_checkable
class SoundClassifier(Protocol):
    """Anything that labels an audio window with AudioSet display names."""

    name: str

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        """Scores in [0, 1] for AudioSet display names, best first."""
        ...


@dataclass(frozen=True)
class ClassifierSettings:
    """Which backend to load and where its files are.

    ``checkpoint`` and ``labels`` are used by the ``cnn`` backend (a torch state
    dict and a text file with one AudioSet display name per line); for ``learned``
    an empty ``checkpoint`` means the shipped model, else a ``sed.pt`` written by
    ``train audio --out`` with its ``sed.json`` beside it;
    ``whisper_model`` names the Whisper-AT model size for ``whisper_at``.
    """

    backend: str = "detectors"
    checkpoint: str = ""
    labels: str = ""
    device: str = "cpu"
    whisper_model: str = "tiny"
    top_k: int = 10
    # Spoken calls for help (pocketsphinx) on windows labelled speech; () is off.
    keywords: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"classifier.backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.top_k < 1:
            raise ValueError(f"classifier.top_k must be >= 1, got {self.top_k}")
        if isinstance(self.keywords, str) or not all(isinstance(k, str) for k in self.keywords):
            raise ValueError(
                f"classifier.keywords must be a list of phrases, got {self.keywords!r}"
            )
        object.__setattr__(self, "keywords", tuple(self.keywords))
        if self.device not in ("cpu", "cuda") and not self.device.startswith("cuda:"):
            raise ValueError(f"classifier.device must be 'cpu' or 'cuda[:N]', got {self.device!r}")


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

    With ``keywords`` set (the default) the backend is wrapped by the keyword
    spotter for spoken calls for help, where pocketsphinx is installed."""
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

"""A small AudioSet-style log-mel CNN in torch, loaded from a configured checkpoint.

No weights ship with the project (none can be downloaded here): train your own or
convert one, save its ``state_dict`` with :func:`save_checkpoint`'s layout, and list
its output classes, one AudioSet display name per line, in a labels file. The
front end is fixed so that a checkpoint means the same thing everywhere: 16 kHz
mono, 4 s (shorter windows are zero-padded, longer ones keep their last 4 s),
25 ms Hann frames at a 10 ms hop, 64 mel bands from 50 Hz to 8 kHz, log(1e-6 + x).

torch is imported only when a model is built.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray
from scipy import signal

from perception.classifier import LabelScores, check_window

RATE = 16000
WINDOW_S = 4.0
N_FFT = 400
HOP = 160
N_MELS = 64
FMIN, FMAX = 50.0, 8000.0


def _hz_to_mel(f: NDArray[np.float64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = 2595.0 * np.log10(1.0 + f / 700.0)
    return out


def _mel_to_hz(m: NDArray[np.float64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = 700.0 * (10.0 ** (m / 2595.0) - 1.0)
    return out


def mel_filterbank(
    n_mels: int = N_MELS, n_fft: int = N_FFT, rate: int = RATE
) -> NDArray[np.float64]:
    """Triangular mel filters, shape (n_mels, n_fft // 2 + 1), each with unit area."""
    freqs = np.fft.rfftfreq(n_fft, 1.0 / rate)
    edges = _mel_to_hz(
        np.linspace(_hz_to_mel(np.array(FMIN)), _hz_to_mel(np.array(FMAX)), n_mels + 2)
    )
    lower, centre, upper = edges[:-2, None], edges[1:-1, None], edges[2:, None]
    rising = (freqs - lower) / (centre - lower)
    falling = (upper - freqs) / (upper - centre)
    bank = np.maximum(0.0, np.minimum(rising, falling))
    bank /= bank.sum(axis=1, keepdims=True) + 1e-12
    return bank


_MEL = mel_filterbank()
_HANN = np.hanning(N_FFT)


def log_mel(mono: NDArray[np.float64]) -> NDArray[np.float32]:
    """(N_MELS, frames) log-mel spectrogram of 16 kHz mono samples, fitted to 4 s."""
    n = int(WINDOW_S * RATE)
    x = mono[-n:] if mono.size >= n else np.pad(mono, (n - mono.size, 0))
    frames = sliding_window_view(x, N_FFT)[::HOP]
    power = np.abs(np.fft.rfft(frames * _HANN, axis=1)) ** 2
    out: NDArray[np.float32] = np.log(1e-6 + power @ _MEL.T).T.astype(np.float32)
    return out


def _torch() -> Any:
    try:
        import torch
    except ImportError as exc:
        raise ModuleNotFoundError(
            "the 'cnn' classifier backend needs torch: pip install 'home-emergency[torch]' "
            "(or set classifier.backend: detectors)"
        ) from exc
    return torch


def build_model(n_labels: int) -> Any:
    """The CNN (about 100k parameters plus 129 per label): 4 conv blocks, global pooling."""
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

    class LogMelCnn(nn.Module):  # type: ignore[misc,name-defined]
        def __init__(self) -> None:
            super().__init__()
            self.norm = nn.BatchNorm2d(1)
            self.features = nn.Sequential(
                block(1, 16, True), block(16, 32, True), block(32, 64, True), block(64, 128, False)
            )
            self.head = nn.Linear(128, n_labels)

        def forward(self, x: Any) -> Any:
            # x: (batch, mels, frames) -> logits (batch, labels)
            h = self.features(self.norm(x.unsqueeze(1)))
            h = h.mean(dim=2)  # over mel bands
            pooled = h.mean(dim=2) + h.amax(dim=2)  # over time: average + max
            return self.head(pooled)

    return LogMelCnn()


def read_labels(path: Path) -> list[str]:
    """One AudioSet display name per line; blank lines are skipped."""
    if not path.is_file():
        raise FileNotFoundError(
            f"CNN labels file {path} not found: put one AudioSet display name per line "
            "there (in the order of the checkpoint's outputs) or fix classifier.labels"
        )
    labels = [line.strip() for line in path.read_text(encoding="utf-8").splitlines()]
    labels = [x for x in labels if x]
    if not labels:
        raise ValueError(f"CNN labels file {path} names no labels")
    return labels


def save_checkpoint(
    checkpoint: Path, labels_path: Path, labels: Sequence[str], seed: int = 0
) -> None:
    """Write a freshly initialised model's state dict and its labels file.

    Used by the tests and the benchmark (random weights: the labels it gives mean
    nothing); a trained model saved the same way loads with :class:`TorchCnnClassifier`.
    """
    torch = _torch()
    torch.manual_seed(seed)
    model = build_model(len(labels))
    checkpoint.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), checkpoint)
    labels_path.write_text("".join(f"{x}\n" for x in labels), encoding="utf-8")


class TorchCnnClassifier:
    """SoundClassifier backed by the log-mel CNN; scores are per-label sigmoids."""

    name = "cnn"

    def __init__(
        self, checkpoint: Path, labels: Path, device: str = "cpu", top_k: int = 10
    ) -> None:
        torch = _torch()
        self._torch = torch
        self.labels = read_labels(Path(labels))
        checkpoint = Path(checkpoint)
        if not checkpoint.is_file():
            raise FileNotFoundError(
                f"CNN checkpoint {checkpoint} not found: put a torch state dict there "
                "(see perception.cnn.save_checkpoint for the layout) or fix "
                "classifier.checkpoint"
            )
        try:
            state = torch.load(checkpoint, map_location=device, weights_only=True)
        except Exception as exc:  # torch raises many types for a corrupt file
            raise ValueError(
                f"CNN checkpoint {checkpoint} is not a torch state dict: {exc}"
            ) from exc
        if not isinstance(state, dict) or "head.weight" not in state:
            raise ValueError(
                f"CNN checkpoint {checkpoint} has no 'head.weight': not a state dict of "
                "perception.cnn.build_model"
            )
        outputs = int(state["head.weight"].shape[0])
        if outputs != len(self.labels):
            raise ValueError(
                f"CNN checkpoint {checkpoint} has {outputs} outputs but the labels file "
                f"{labels} names {len(self.labels)} labels: they must match one to one"
            )
        model = build_model(outputs)
        try:
            model.load_state_dict(state)
        except RuntimeError as exc:
            raise ValueError(f"CNN checkpoint {checkpoint} does not fit the model: {exc}") from exc
        self.model = model.to(device).eval()
        self.device = device
        self.top_k = top_k

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        mono = check_window(window, rate)
        if rate != RATE:
            g = int(np.gcd(int(rate), RATE))
            mono = signal.resample_poly(mono, RATE // g, int(rate) // g)
        features = self._torch.from_numpy(log_mel(mono)).unsqueeze(0).to(self.device)
        with self._torch.inference_mode():
            probs = self._torch.sigmoid(self.model(features))[0].cpu().numpy()
        order = np.argsort(-probs, kind="stable")[: self.top_k]
        return [(self.labels[i], float(probs[i])) for i in order]

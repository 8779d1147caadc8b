"""Spoken calls for help: keyword spotting with pocketsphinx, only while someone speaks.

A calm "help me" sounds like any other speech to a sound-event model; a keyword
spotter listens for the words. pocketsphinx (CMU Sphinx) ships an English
acoustic model and dictionary in its wheel, runs offline, and its keyphrase
search costs a fraction of full recognition. It runs only on windows the sound
model already calls speech (or a shout), and only on the newest ``tail_s``
seconds of the window: at a 1 s hop each stretch of speech is searched twice.

``KeywordClassifier`` wraps any classifier and adds the label "Call for help"
(``config/triggers.yaml`` lists it under distress) with the spotter's score.
"""

from __future__ import annotations

import logging
import re
import tempfile
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from perception.classifier import LabelScores, SoundClassifier, check_window

log = logging.getLogger(__name__)

RATE = 16000
CALL_FOR_HELP = "Call for help"
DEFAULT_PHRASES: tuple[str, ...] = (
    "help",
    "help me",
    "somebody help",
    "call an ambulance",
    "i've fallen",
    "i have fallen",
)
# Keyphrase detection thresholds (pocketsphinx's scale: smaller finds more). Short
# phrases need a stricter one, or every "hello" or "health" is a call for help.
_THRESHOLD_BY_WORDS = {1: 1e-20, 2: 1e-30, 3: 1e-40}


def _threshold(phrase: str) -> float:
    return _THRESHOLD_BY_WORDS.get(len(phrase.split()), 1e-40)


class KeywordSpotter:
    """pocketsphinx keyphrase search for a list of phrases (lower case, English)."""

    def __init__(self, phrases: Sequence[str] = DEFAULT_PHRASES) -> None:
        try:
            from pocketsphinx import get_model_path
        except ImportError as exc:
            raise ModuleNotFoundError(
                "keyword spotting needs pocketsphinx: pip install 'home-emergency[audio]'"
            ) from exc
        model = Path(get_model_path())
        words = _dictionary_words(model / "en-us" / "cmudict-en-us.dict")
        clean: list[str] = []
        for p in phrases:
            q = re.sub(r"[^a-z' ]", " ", p.lower()).split()
            missing = [w for w in q if w not in words]
            if not q or missing:
                raise ValueError(
                    f"keyword phrase {p!r} has words the English dictionary lacks: {missing}"
                )
            clean.append(" ".join(q))
        self.phrases = tuple(clean)
        self._model = model
        self._decoder: Any = None  # built on first use: it takes ~2 s to load

    def _load(self) -> Any:
        from pocketsphinx import Decoder

        self._dir = tempfile.TemporaryDirectory(prefix="kws-")
        kws = Path(self._dir.name) / "phrases.kws"
        kws.write_text("".join(f"{p} /{_threshold(p):.0e}/\n" for p in self.phrases))
        return Decoder(
            hmm=str(self._model / "en-us" / "en-us"),
            dict=str(self._model / "en-us" / "cmudict-en-us.dict"),
            kws=str(kws),
            loglevel="FATAL",
            samprate=RATE,
        )

    def spot(self, mono: NDArray[np.float64]) -> str | None:
        """The first phrase heard in 16 kHz mono samples, or None."""
        pcm = (np.clip(mono, -1.0, 1.0) * 32767).astype("<i2").tobytes()
        if self._decoder is None:
            self._decoder = self._load()
        d = self._decoder
        d.start_utt()
        d.process_raw(pcm, full_utt=False)
        d.end_utt()
        if d.hyp() is None:
            return None
        for seg in d.seg():
            word = str(seg.word).strip()
            if word in self.phrases:
                return word
        return None


@lru_cache(maxsize=2)
def _dictionary_words(path: Path) -> frozenset[str]:
    out = set()
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            w = line.split(" ", 1)[0]
            out.add(re.sub(r"\(\d+\)$", "", w))
    return frozenset(out)


class KeywordClassifier:
    """A classifier plus keyword spotting on the windows it labels speech or a shout."""

    def __init__(
        self,
        inner: SoundClassifier,
        spotter: KeywordSpotter,
        gate_labels: Sequence[str] = ("Speech", "Shout", "Yell"),
        gate: float = 0.3,
        tail_s: float = 1.5,
    ) -> None:
        self.inner = inner
        self.name = f"{inner.name}+keywords"
        self.spotter = spotter
        self.gate_labels = frozenset(gate_labels)
        self.gate = gate
        self.tail = int(tail_s * RATE)
        self.spotted = 0  # windows where a phrase was heard
        self.searched = 0  # windows the spotter ran on

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        labels = self.inner.classify(window, rate)
        if not any(lbl in self.gate_labels and s >= self.gate for lbl, s in labels):
            return labels
        mono = check_window(window, rate)
        if rate != RATE:
            g = int(np.gcd(int(rate), RATE))
            mono = signal.resample_poly(mono, RATE // g, int(rate) // g)
        peak = float(np.max(np.abs(mono))) + 1e-9
        # pocketsphinx expects speech near full scale: a far voice is quiet.
        seg = mono[-self.tail :] * min(0.5 / peak, 1000.0)
        self.searched += 1
        phrase = self.spotter.spot(seg)
        if phrase is None:
            return labels
        self.spotted += 1
        return sorted([*labels, (CALL_FOR_HELP, 0.95)], key=lambda kv: -kv[1])


def spotter_or_none(phrases: Sequence[str]) -> KeywordSpotter | None:
    """A spotter, or None (logged) where pocketsphinx is not installed."""
    try:
        return KeywordSpotter(phrases)
    except ModuleNotFoundError as exc:
        log.warning("keyword spotting off: %s", exc)
        return None

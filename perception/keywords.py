"""Spoken calls for help: keyword spotting with pocketsphinx, only while someone speaks.

A calm "help me" sounds like any other speech to a sound-event model; a keyword
spotter listens for the words. pocketsphinx (CMU Sphinx) ships an English
acoustic model and dictionary in its wheel, runs offline, and its keyphrase
search costs a fraction of full recognition.

What keeps it cheap and quiet on everyday talk (each measured on speech in other
languages and synthetic voices, where the spotter alone heard "help" in one-word
utterances dozens of times an hour):

- it runs only on windows the sound model calls speech (or a shout), and only on
  a short utterance (:func:`last_utterance`: at most ``max_utterance_s`` of sound
  between pauses) that ended in the newest second of the window: at a 1 s hop each
  utterance is searched once, and long sentences, where a call for help is not on
  its own, never are;
- a one-word phrase ("help") counts only when heard again within ``repeat_s``: a
  person calling for help repeats it; a word in a foreign list or a game is once;
- a phrase heard is reported in the windows that still hold it (``hold_windows``),
  so the two-window rule of ``config/triggers.yaml`` applies to it as to any label.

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
# Keyphrase detection thresholds (pocketsphinx's scale: smaller finds more), by
# words in the phrase. Looser ones were tried and dropped: in the held-out evaluation
# (a diagnosis, not a choice: these are the values from before) 1e-30 heard "help" in
# 94 of 150 single words in many languages, and even 1e-10 in 10.
_THRESHOLD_BY_WORDS = {1: 1e-20, 2: 1e-30}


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
        """The longest phrase heard in 16 kHz mono samples (in words: "help me" over the
        "help" inside it), or None."""
        pcm = (np.clip(mono, -1.0, 1.0) * 32767).astype("<i2").tobytes()
        if self._decoder is None:
            self._decoder = self._load()
        d = self._decoder
        d.start_utt()
        d.process_raw(pcm, full_utt=False)
        d.end_utt()
        if d.hyp() is None:
            return None
        heard = [str(seg.word).strip() for seg in d.seg()]
        heard = [w for w in heard if w in self.phrases]
        return max(heard, key=lambda w: len(w.split()), default=None)


@lru_cache(maxsize=2)
def _dictionary_words(path: Path) -> frozenset[str]:
    out = set()
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            w = line.split(" ", 1)[0]
            out.add(re.sub(r"\(\d+\)$", "", w))
    return frozenset(out)


FRAME_S = 0.02


def last_utterance(
    mono: NDArray[np.float64],
    rate: int = RATE,
    max_utterance_s: float = 2.5,
    newest_s: float = 1.0,
) -> tuple[int, int] | None:
    """(start, end) samples of the window's last utterance, or None if there is none to
    search: a run of 20 ms frames within 20 dB of the loudest (gaps up to 0.3 s
    bridged) that starts after the window does, lasts at most ``max_utterance_s``, and
    ended in the newest ``newest_s`` with at least 0.3 s of quieter sound after it."""
    frame = int(FRAME_S * rate)
    n = mono.size // frame
    if n < 20:
        return None
    e = 10.0 * np.log10(np.mean(mono[: n * frame].reshape(n, frame) ** 2, axis=1) + 1e-12)
    active = (e >= e.max() - 20.0) & (e >= np.percentile(e, 20) + 6.0)
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return None
    end = int(idx[-1]) + 1
    start = end - 1
    gap = int(0.3 / FRAME_S)
    for i in idx[::-1]:
        if start - i > gap:
            break
        start = int(i)
    after = n - end
    newest = int(newest_s / FRAME_S)
    if start == 0 or after < gap or after > newest + gap:
        return None
    if (end - start) * FRAME_S > max_utterance_s:
        return None
    return start * frame, end * frame


class KeywordClassifier:
    """A classifier plus keyword spotting on the short utterances of speech windows."""

    def __init__(
        self,
        inner: SoundClassifier,
        spotter: KeywordSpotter,
        gate_labels: Sequence[str] = ("Speech", "Shout", "Yell"),
        gate: float = 0.3,
        max_utterance_s: float = 2.5,
        repeat_s: float = 8.0,
        hold_windows: int = 2,
        hop_s: float = 1.0,
    ) -> None:
        self.inner = inner
        self.name = f"{inner.name}+keywords"
        self.spotter = spotter
        self.gate_labels = frozenset(gate_labels)
        self.gate = gate
        self.max_utterance_s = max_utterance_s
        self.repeat_windows = int(round(repeat_s / hop_s))
        self.hold_windows = hold_windows
        self.spotted = 0  # utterances where a phrase was heard
        self.searched = 0  # utterances the spotter ran on
        # Windows since the last one-word phrase (for the repeat), and how many more
        # windows report the phrase heard.
        self._since_single = 10**6
        self._hold = 0

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        labels = self.inner.classify(window, rate)
        self._since_single += 1
        heard = self._hold > 0
        self._hold = max(0, self._hold - 1)
        if any(lbl in self.gate_labels and s >= self.gate for lbl, s in labels):
            heard = self._search(window, rate) or heard
        if not heard:
            return labels
        return sorted([*labels, (CALL_FOR_HELP, 0.95)], key=lambda kv: -kv[1])

    def _search(self, window: NDArray[np.float32], rate: int) -> bool:
        mono = check_window(window, rate)
        if rate != RATE:
            g = int(np.gcd(int(rate), RATE))
            mono = signal.resample_poly(mono, RATE // g, int(rate) // g)
        utt = last_utterance(mono, RATE, self.max_utterance_s)
        if utt is None:
            return False
        lo = max(0, utt[0] - int(0.3 * RATE))
        seg = mono[lo : utt[1] + int(0.3 * RATE)]
        # pocketsphinx expects speech near full scale: a far voice is quiet.
        seg = seg * min(0.5 / (float(np.max(np.abs(seg))) + 1e-9), 1000.0)
        self.searched += 1
        phrase = self.spotter.spot(seg)
        if phrase is None:
            return False
        if len(phrase.split()) == 1:
            again = self._since_single <= self.repeat_windows
            self._since_single = 0
            if not again:
                return False
        self.spotted += 1
        self._hold = self.hold_windows - 1
        return True


def spotter_or_none(phrases: Sequence[str]) -> KeywordSpotter | None:
    """A spotter, or None (logged) where pocketsphinx is not installed."""
    try:
        return KeywordSpotter(phrases)
    except ModuleNotFoundError as exc:
        log.warning("keyword spotting off: %s", exc)
        return None

"""Spoken calls for help: pocketsphinx keyword spotting, only on speech windows."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from numpy.typing import NDArray

from perception.classifier import LabelScores
from perception.keywords import CALL_FOR_HELP, KeywordClassifier, KeywordSpotter

pytest.importorskip("pocketsphinx")
RATE = 16000


class Fixed:
    """A stand-in sound model that always returns the same labels."""

    name = "fixed"

    def __init__(self, labels: LabelScores) -> None:
        self.labels = labels

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        return list(self.labels)


def _speech(text: str) -> NDArray[np.float32]:
    if shutil.which("espeak-ng") is None:
        pytest.skip("espeak-ng is not installed")
    from sim_backend.bench.audio_synth import espeak

    x = espeak(text, "en", 50, 150)
    assert x is not None
    out = np.zeros(4 * RATE, np.float32)
    seg = x[: int(1.6 * RATE)]
    out[-seg.size - 4000 : -4000] = seg * 0.3
    return out[:, None]


@pytest.fixture(scope="module")
def spotter() -> KeywordSpotter:
    return KeywordSpotter()


def test_help_is_heard_in_speech_and_calm_talk_is_not(spotter: KeywordSpotter) -> None:
    clf = KeywordClassifier(Fixed([("Speech", 0.9)]), spotter)
    labels = clf.classify(_speech("help"), RATE)
    assert labels[0] == (CALL_FOR_HELP, 0.95)
    assert CALL_FOR_HELP not in dict(clf.classify(_speech("I will call you back later"), RATE))
    assert clf.searched == 2 and clf.spotted == 1


def test_spotter_runs_only_when_someone_speaks(spotter: KeywordSpotter) -> None:
    clf = KeywordClassifier(Fixed([("Music", 0.9), ("Speech", 0.1)]), spotter)
    assert clf.classify(_speech("help"), RATE) == [("Music", 0.9), ("Speech", 0.1)]
    assert clf.searched == 0


def test_phrases_must_be_in_the_dictionary() -> None:
    with pytest.raises(ValueError, match="dictionary"):
        KeywordSpotter(["help", "zzqxv"])

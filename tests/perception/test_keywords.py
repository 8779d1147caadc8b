"""Spoken calls for help: pocketsphinx keyword spotting on the short utterances of
speech windows, a one-word phrase only when repeated."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from numpy.typing import NDArray

from perception.classifier import LabelScores
from perception.keywords import CALL_FOR_HELP, KeywordClassifier, KeywordSpotter, last_utterance
from perception.triggers import TriggerRules, TriggerSettings

pytest.importorskip("pocketsphinx")
RATE = 16000
WIN = 4 * RATE


class Fixed:
    """A stand-in sound model that always returns the same labels."""

    name = "fixed"

    def __init__(self, labels: LabelScores) -> None:
        self.labels = labels

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        return list(self.labels)


def _said(text: str) -> NDArray[np.float32]:
    if shutil.which("espeak-ng") is None:
        pytest.skip("espeak-ng is not installed")
    from sim_backend.bench.audio_synth import espeak

    x = espeak(text, "en", 50, 150)
    assert x is not None
    return x * np.float32(0.3)


def _stream(*parts: NDArray[np.float32] | float) -> NDArray[np.float32]:
    """Utterances and pauses (seconds) after 4 s of quiet, then 4 s of quiet."""
    pieces = [np.zeros(WIN, np.float32)]
    for p in parts:
        pieces.append(np.zeros(int(p * RATE), np.float32) if isinstance(p, float) else p)
    pieces.append(np.zeros(WIN, np.float32))
    x = np.concatenate(pieces)
    return x + np.random.default_rng(0).standard_normal(x.size).astype(np.float32) * 1e-4


def _heard(clf: KeywordClassifier, audio: NDArray[np.float32]) -> list[bool]:
    """Per 1 s-hop window: was "Call for help" among its labels."""
    return [
        CALL_FOR_HELP in dict(clf.classify(audio[s : s + WIN, None], RATE))
        for s in range(0, audio.size - WIN + 1, RATE)
    ]


@pytest.fixture(scope="module")
def spotter() -> KeywordSpotter:
    return KeywordSpotter()


def test_help_me_is_heard_in_two_windows_and_triggers_once(spotter: KeywordSpotter) -> None:
    clf = KeywordClassifier(Fixed([("Speech", 0.9)]), spotter)
    audio = _stream(_said("help me"))
    heard = _heard(clf, audio)
    # Searched once, reported in the window that heard it and the next (the phrase is
    # still in it), so the two-window trigger rule fires once.
    assert clf.searched == 1 and clf.spotted == 1
    first = heard.index(True)
    assert heard[first : first + 2] == [True, True] and sum(heard) == 2
    rules = TriggerRules(
        TriggerSettings.from_mapping({"classes": {"distress": {"min_windows": 2}}})
    )
    windows = [[(CALL_FOR_HELP, 0.95)] if h else [("Speech", 0.9)] for h in heard]
    fired = [rules.match(labels, float(k)) for k, labels in enumerate(windows)]
    assert [m[0] for m in fired if m is not None] == ["distress"]


def test_calm_talk_is_not_a_call_for_help(spotter: KeywordSpotter) -> None:
    clf = KeywordClassifier(Fixed([("Speech", 0.9)]), spotter)
    audio = _stream(_said("I will call you back"), 0.8, _said("the kettle has boiled"))
    assert not any(_heard(clf, audio))
    assert clf.searched == 2


def test_one_word_help_counts_only_when_repeated(spotter: KeywordSpotter) -> None:
    once = KeywordClassifier(Fixed([("Speech", 0.9)]), spotter)
    assert not any(_heard(once, _stream(_said("help"))))
    assert once.searched == 1
    twice = KeywordClassifier(Fixed([("Speech", 0.9)]), spotter)
    assert any(_heard(twice, _stream(_said("help"), 0.6, _said("help"))))
    assert twice.spotted == 1


def test_long_sentences_are_not_searched(spotter: KeywordSpotter) -> None:
    clf = KeywordClassifier(Fixed([("Speech", 0.9)]), spotter, max_utterance_s=1.0)
    _heard(clf, _stream(_said("could you please pass me the salt and the pepper")))
    assert clf.searched == 0


def test_spotter_runs_only_when_someone_speaks(spotter: KeywordSpotter) -> None:
    clf = KeywordClassifier(Fixed([("Music", 0.9), ("Speech", 0.1)]), spotter)
    assert not any(_heard(clf, _stream(_said("help me"))))
    assert clf.searched == 0


def test_last_utterance_is_the_one_that_just_ended() -> None:
    x = np.full(WIN, 1e-4)
    x[int(2.2 * RATE) : int(3.0 * RATE)] = 0.3  # ends 1.0 s before the window does
    assert last_utterance(x) == (int(2.2 * RATE), int(3.0 * RATE))
    early = np.full(WIN, 1e-4)
    early[int(1.0 * RATE) : int(1.5 * RATE)] = 0.3  # ended 2.5 s ago: searched before
    assert last_utterance(early) is None
    going = np.full(WIN, 1e-4)
    going[int(3.5 * RATE) :] = 0.3  # still talking at the window's end
    assert last_utterance(going) is None


def test_phrases_must_be_in_the_dictionary() -> None:
    with pytest.raises(ValueError, match="dictionary"):
        KeywordSpotter(["help", "zzqxv"])

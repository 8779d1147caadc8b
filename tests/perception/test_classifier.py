"""Sound sources and the weight-free detector bank: right labels, up close and far away."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from perception.classifier import ClassifierSettings, SoundClassifier, load_classifier
from perception.detectors import LABELS, DetectorBank
from sim_backend.sound_sources import (
    DISTRACTOR_KINDS,
    EMERGENCY_KINDS,
    SOURCE_KINDS,
    SOURCE_LABELS,
    mix_at,
    noise_floor,
    render_source,
)

RATE = 16000
# Labels that start a search with the default trigger lists.
EMERGENCY_LABELS = {
    "Thump, thud",
    "Thunk",
    "Smoke detector, smoke alarm",
    "Fire alarm",
    "Screaming",
    "Shout",
    "Yell",
}
PERIODIC = {"smoke_alarm_t3", "co_alarm_t4", "low_freq_alarm_520", "tv"}


def window(
    kind: str, seed: int, atten_db: float = 0.0, rate: int = RATE, noise_db: float = -50.0
) -> NDArray[np.float32]:
    """A 4 s (frames, 1) window holding ``kind`` heard ``atten_db`` down in noise."""
    rng = np.random.default_rng(seed)
    if kind in PERIODIC:
        src = render_source(kind, rate, rng, duration=4.0)
        start = 0
    else:
        src = render_source(kind, rate, rng)
        start = int(rng.uniform(0.1, 0.5) * rate)
    bg = noise_floor(rate, 4.0, noise_db, rng)
    return mix_at(bg, src, start, -atten_db)[:, None]


@pytest.fixture(scope="module")
def bank() -> DetectorBank:
    return DetectorBank()


# ----------------------------------------------------------------- sources


@pytest.mark.parametrize("kind", SOURCE_KINDS)
def test_render_is_deterministic_mono_and_normalised(kind: str) -> None:
    a = render_source(kind, RATE, np.random.default_rng(7))
    b = render_source(kind, RATE, np.random.default_rng(7))
    c = render_source(kind, RATE, np.random.default_rng(8))
    assert a.dtype == np.float32 and a.ndim == 1
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(np.isfinite(a))
    peak = float(np.max(np.abs(a)))
    if kind == "silence":
        assert peak < 1e-3
    else:
        assert 0.5 <= peak <= 0.9


def test_render_duration_pads_one_shots_and_repeats_patterns() -> None:
    fall = render_source("person_fall", RATE, np.random.default_rng(0), duration=2.0)
    assert fall.size == 2 * RATE
    assert np.max(np.abs(fall[RATE:])) < 1e-3  # one sound, then quiet
    alarm = render_source("smoke_alarm_t3", RATE, np.random.default_rng(0), duration=8.0)
    assert alarm.size == 8 * RATE
    # The T3 cycle repeats every 4 s.
    assert np.max(np.abs(alarm[4 * RATE + RATE // 4 : 4 * RATE + RATE // 2])) > 0.3


def envelope_on(x: NDArray[np.float32], t: float) -> bool:
    i = int(t * RATE)
    return float(np.sqrt(np.mean(x[i : i + 160] ** 2))) > 0.05


def test_alarm_temporal_patterns() -> None:
    t3 = render_source("smoke_alarm_t3", RATE, np.random.default_rng(1))
    on_off = [envelope_on(t3, t) for t in (0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.5)]
    assert on_off == [True, False, True, False, True, False, False]
    t4 = render_source("co_alarm_t4", RATE, np.random.default_rng(1))
    pulses = [envelope_on(t4, t) for t in (0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 1.5, 3.0)]
    assert pulses == [True, False, True, False, True, False, True, False, False]
    # The 3.1 kHz piezo tone and the 520 Hz square wave.
    spec = np.abs(np.fft.rfft(t3[: RATE // 2]))
    assert 3000 <= np.argmax(spec) * 2 <= 3200
    low = render_source("low_freq_alarm_520", RATE, np.random.default_rng(1))
    spec = np.abs(np.fft.rfft(low[: RATE // 2]))
    assert 510 <= np.argmax(spec) * 2 <= 530


def test_render_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="unknown sound source kind 'gunshot'"):
        render_source("gunshot", RATE, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rate"):
        render_source("scream", 4000, np.random.default_rng(0))
    with pytest.raises(ValueError, match="duration"):
        render_source("scream", RATE, np.random.default_rng(0), duration=0.0)


def test_every_kind_has_a_ground_truth_label_the_bank_knows() -> None:
    assert set(SOURCE_LABELS) == set(SOURCE_KINDS)
    assert EMERGENCY_KINDS | DISTRACTOR_KINDS | {"co_alarm_t4"} == set(SOURCE_KINDS)
    assert set(SOURCE_LABELS.values()) <= set(LABELS)


# -------------------------------------------------------------- classifier


@pytest.mark.parametrize("kind", SOURCE_KINDS)
def test_each_kind_gets_its_label(bank: DetectorBank, kind: str) -> None:
    for seed in range(3):
        labels = bank.classify(window(kind, seed), RATE)
        assert labels[0][0] == SOURCE_LABELS[kind], (seed, labels[:3])


@pytest.mark.parametrize("kind", sorted(EMERGENCY_KINDS | {"co_alarm_t4"}))
@pytest.mark.parametrize("atten_db", [20.0, 30.0])
def test_emergencies_heard_from_another_room(
    bank: DetectorBank, kind: str, atten_db: float
) -> None:
    for seed in range(3):
        labels = bank.classify(window(kind, seed, atten_db), RATE)
        assert labels[0][0] == SOURCE_LABELS[kind], (seed, labels[:3])
        assert labels[0][1] >= 0.5


@pytest.mark.parametrize("kind", sorted(DISTRACTOR_KINDS))
@pytest.mark.parametrize("atten_db", [0.0, 20.0])
def test_distractors_never_get_an_emergency_label(
    bank: DetectorBank, kind: str, atten_db: float
) -> None:
    for seed in range(4):
        labels = bank.classify(window(kind, seed, atten_db), RATE)
        alarming = [(lab, s) for lab, s in labels if lab in EMERGENCY_LABELS and s >= 0.5]
        assert alarming == [], (seed, labels[:3])


def test_co_alarm_is_an_alarm_but_not_a_fire_alarm(bank: DetectorBank) -> None:
    scores = dict(bank.classify(window("co_alarm_t4", 0), RATE))
    assert scores["Alarm"] > 0.8
    assert scores.get("Fire alarm", 0.0) < 0.5
    assert scores.get("Smoke detector, smoke alarm", 0.0) < 0.5


@pytest.mark.parametrize("rate", [8000, 22050, 44100, 48000])
def test_other_rates_and_multichannel(bank: DetectorBank, rate: int) -> None:
    for kind in ("person_fall", "smoke_alarm_t3", "help_call", "dishes"):
        mono = window(kind, 3, 10.0, rate=rate)[:, 0]
        # Four microphones at slightly different gains: classified on their mean.
        multi = np.stack([mono, 0.8 * mono, 0.9 * mono, mono], axis=1)
        assert bank.classify(multi, rate)[0][0] == SOURCE_LABELS[kind], (kind, rate)


def test_scores_are_finite_in_range_and_sorted(bank: DetectorBank) -> None:
    rng = np.random.default_rng(0)
    loud_noise = np.clip(rng.standard_normal((4 * RATE, 2)), -1, 1).astype(np.float32)
    for w in (window("tv", 0), np.zeros((4 * RATE, 1), np.float32), loud_noise):
        labels = bank.classify(w, RATE)
        scores = [s for _, s in labels]
        assert all(np.isfinite(s) and 0.0 <= s <= 1.0 for s in scores)
        assert scores == sorted(scores, reverse=True)
    assert bank.classify(np.zeros((4 * RATE, 1), np.float32), RATE)[0][0] == "Silence"


def test_short_window_still_classified(bank: DetectorBank) -> None:
    short = window("person_fall", 0)[: RATE // 100]  # 10 ms: shorter than one frame
    labels = bank.classify(short, RATE)
    assert all(np.isfinite(s) for _, s in labels)


@pytest.mark.parametrize(
    ("bad", "rate", "message"),
    [
        (np.zeros((2, 3, 4), np.float32), RATE, "shape"),
        (np.zeros((0, 1), np.float32), RATE, "empty"),
        (np.zeros((4, 64000), np.float32), RATE, "transpose"),
        (np.zeros((64000, 1), np.int16), RATE, "floating point"),
        (np.full((64000, 1), np.nan, np.float32), RATE, "NaN"),
        (np.zeros((64000, 1), np.float32), 4000, "sample rate"),
    ],
)
def test_bad_windows_raise_clear_errors(
    bank: DetectorBank, bad: NDArray[np.float32], rate: int, message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        bank.classify(bad, rate)


def test_load_classifier_detectors_and_settings_validation() -> None:
    clf = load_classifier(ClassifierSettings())
    assert isinstance(clf, SoundClassifier)
    assert clf.name == "detectors"
    with pytest.raises(ValueError, match=r"backend"):
        ClassifierSettings(backend="yamnet")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"top_k"):
        ClassifierSettings(top_k=0)
    with pytest.raises(FileNotFoundError, match=r"classifier\.checkpoint"):
        load_classifier(ClassifierSettings(backend="cnn"))


# ------------------------------------------------------------ model backends

CNN_LABELS = ["Thump, thud", "Smoke detector, smoke alarm", "Screaming", "Speech", "Silence"]


def test_cnn_checkpoint_loads_and_classifies(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from perception.cnn import TorchCnnClassifier, save_checkpoint

    ckpt, labels = tmp_path / "cnn.pt", tmp_path / "labels.txt"
    save_checkpoint(ckpt, labels, CNN_LABELS, seed=1)
    clf = load_classifier(
        ClassifierSettings(backend="cnn", checkpoint=str(ckpt), labels=str(labels), top_k=3)
    )
    assert isinstance(clf, TorchCnnClassifier) and clf.name == "cnn"
    out = clf.classify(window("scream", 0), RATE)
    assert len(out) == 3
    assert {lab for lab, _ in out} <= set(CNN_LABELS)
    scores = [s for _, s in out]
    assert scores == sorted(scores, reverse=True)
    assert all(0.0 <= s <= 1.0 for s in scores)
    # Deterministic: the same weights give the same scores; other rates, stereo, short.
    again = TorchCnnClassifier(ckpt, labels, top_k=3).classify(window("scream", 0), RATE)
    assert again == out
    stereo = np.repeat(window("dishes", 1, rate=44100), 2, axis=1)
    assert len(clf.classify(stereo, 44100)) == 3
    assert len(clf.classify(window("dishes", 1)[:8000], RATE)) == 3
    with pytest.raises(ValueError, match="NaN"):
        clf.classify(np.full((RATE, 1), np.nan, np.float32), RATE)


def test_cnn_is_small() -> None:
    pytest.importorskip("torch")
    from perception.cnn import build_model

    params = sum(p.numel() for p in build_model(10).parameters())
    assert 80_000 <= params <= 130_000


def test_cnn_errors_say_what_is_wrong(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from perception.cnn import TorchCnnClassifier, save_checkpoint

    ckpt, labels = tmp_path / "cnn.pt", tmp_path / "labels.txt"
    save_checkpoint(ckpt, labels, CNN_LABELS)
    with pytest.raises(FileNotFoundError, match="checkpoint .*missing.pt not found"):
        TorchCnnClassifier(tmp_path / "missing.pt", labels)
    with pytest.raises(FileNotFoundError, match="labels file .*nolabels.txt not found"):
        TorchCnnClassifier(ckpt, tmp_path / "nolabels.txt")
    fewer = tmp_path / "fewer.txt"
    fewer.write_text("Thump, thud\nSpeech\n")
    with pytest.raises(ValueError, match="5 outputs but the labels file .* names 2 labels"):
        TorchCnnClassifier(ckpt, fewer)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a torch state dict"):
        TorchCnnClassifier(junk, labels)
    empty = tmp_path / "empty.txt"
    empty.write_text("\n\n")
    with pytest.raises(ValueError, match="names no labels"):
        TorchCnnClassifier(ckpt, empty)


def test_whisper_at_missing_says_what_to_install() -> None:
    import importlib.util

    if importlib.util.find_spec("whisper_at") is not None:
        pytest.skip("whisper_at is installed here")
    with pytest.raises(ModuleNotFoundError, match="pip install whisper-at") as err:
        load_classifier(ClassifierSettings(backend="whisper_at"))
    assert "classifier.backend: detectors" in str(err.value)


@pytest.mark.parametrize("kind", ["smoke_alarm_t3", "low_freq_alarm_520"])
def test_t3_found_wherever_the_window_starts_in_the_cycle(bank: DetectorBank, kind: str) -> None:
    rng = np.random.default_rng(4)
    audio = mix_at(noise_floor(RATE, 8.5, -50, rng), render_source(kind, RATE, rng, 8.5), 0, -25)
    for offset in np.arange(0.0, 4.0, 0.5):
        i = int(offset * RATE)
        top = bank.classify(audio[i : i + 4 * RATE, None], RATE)[0]
        assert top[0] == SOURCE_LABELS[kind] and top[1] >= 0.5, (offset, top)

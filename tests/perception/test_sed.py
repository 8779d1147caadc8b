"""The shipped learned sound-event model: it loads, is small, and hears what matters."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception import sed
from perception.classifier import ClassifierSettings, load_classifier
from perception.triggers import TriggerRules, TriggerSettings
from sim_backend.sound_sources import mix_at, noise_floor, render_source

RATE = 16000
CONFIG = Path(__file__).resolve().parents[2] / "config" / "triggers.yaml"


@pytest.fixture(scope="module")
def clf() -> sed.LearnedClassifier:
    return sed.LearnedClassifier()


def _window(kind: str, seed: int, atten_db: float = 0.0, at: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    src = render_source(kind, RATE, rng, 4.0 - at if kind.endswith(("t3", "t4")) else None)
    bg = noise_floor(RATE, 4.0, -50.0, rng, pink=True)
    return mix_at(bg, src, int(at * RATE), -atten_db)[:, None]


def test_shipped_weights_are_small_and_name_their_classes() -> None:
    assert sed.WEIGHTS.is_file() and sed.METADATA.is_file()
    assert sed.WEIGHTS.stat().st_size < 5_000_000
    meta = sed.SedMetadata.read(sed.METADATA)
    assert set(meta.classes) == set(sed.CLASSES)
    assert all(0.0 < t < 1.0 for t in meta.thresholds.values())
    # The test split's packages were never trained on or used for thresholds.
    info = meta.info
    assert not set(info["test_packages"]) & set(info["train_packages"] + info["val_packages"])


def test_synthetic_t3_alarm_is_a_smoke_alarm(clf: sed.LearnedClassifier) -> None:
    for seed in range(3):
        labels = clf.classify(_window("smoke_alarm_t3", seed, at=0.0), RATE)
        assert labels[0][0] == "Smoke detector, smoke alarm", labels[:3]
        assert labels[0][1] >= 0.5


def test_rendered_thud_is_a_thud(clf: sed.LearnedClassifier) -> None:
    """A loud rendered fall: "impact" is the model's most likely event class (raw
    probability over 0.5). Its calibrated score stays under the validation threshold
    (docs/audio.md says by how much), so this checks the label, not a trigger."""
    idx = {c: i for i, c in enumerate(sed.CLASSES)}
    events = [idx[c] for c in ("impact", "glass", "smoke_alarm", "co_alarm", "scream", "shout")]
    for seed in range(3):
        mono = _window("person_fall", seed, at=1.5)[:, 0].astype(np.float64)
        p = clf.probabilities(mono)
        assert p[idx["impact"]] >= 0.5, p
        assert max(events, key=lambda i: p[i]) == idx["impact"], p


def test_co_alarm_starts_the_fire_response(clf: sed.LearnedClassifier) -> None:
    import yaml

    rules = TriggerRules(TriggerSettings.from_dict(yaml.safe_load(CONFIG.read_text())["triggers"]))
    labels = clf.classify(_window("co_alarm_t4", 0, at=0.2), RATE)
    hit = rules.match(labels, 10.0)
    assert hit is not None and hit[0] == "fire", labels[:3]


def test_quiet_room_and_speech_start_nothing(clf: sed.LearnedClassifier) -> None:
    import yaml

    rules = TriggerRules(TriggerSettings.from_dict(yaml.safe_load(CONFIG.read_text())["triggers"]))
    for kind in ("silence", "speech"):
        labels = clf.classify(_window(kind, 1, at=0.2), RATE)
        assert rules.match(labels, 100.0) is None, (kind, labels[:3])


def test_numpy_forward_equals_torch() -> None:
    torch = pytest.importorskip("torch")
    model = sed.build_model(len(sed.CLASSES))
    state = sed.load_weights(sed.WEIGHTS)
    model.load_state_dict({k: torch.from_numpy(v) for k, v in state.items()}, strict=False)
    model.eval()
    x = sed.features(np.random.default_rng(0).standard_normal(4 * RATE) * 0.05)
    with torch.inference_mode():
        want = model(torch.from_numpy(x)[None])[0].numpy()
    got = sed.NumpySed(state).logits(x)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)


def test_learned_backend_is_selectable() -> None:
    clf = load_classifier(ClassifierSettings(backend="learned"))
    assert clf.name == "learned"


def test_bad_model_files_say_what_is_wrong(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="train audio"):
        sed.LearnedClassifier(tmp_path / "sed.npz", sed.METADATA)
    (tmp_path / "sed.npz").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="train audio"):
        sed.LearnedClassifier(tmp_path / "sed.npz", sed.METADATA)
    with pytest.raises(FileNotFoundError, match="train audio"):
        sed.LearnedClassifier(sed.WEIGHTS, tmp_path / "missing.json")

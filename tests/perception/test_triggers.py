"""Trigger rules: label lists per emergency class, thresholds and debounce."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from perception.detectors import DetectorBank
from perception.triggers import TriggerClass, TriggerClasses, TriggerRules, TriggerSettings
from sim_backend.sound_sources import mix_at, noise_floor, render_source

CONFIG = Path(__file__).resolve().parents[2] / "config" / "triggers.yaml"


def test_defaults_are_the_paper_lists_plus_co_and_calls_for_help() -> None:
    rules = TriggerRules()
    assert rules.labels_for("fall") == ("Thump, thud", "Thunk")
    assert rules.labels_for("fire") == (
        "Smoke detector, smoke alarm",
        "Fire alarm",
        "Carbon monoxide detector",
    )
    # The plural names of older configs and episode files mean the same classes.
    assert rules.labels_for("falls") == rules.labels_for("fall")
    assert rules.labels_for("distress") == ("Screaming", "Shout", "Yell", "Call for help")
    with pytest.raises(ValueError, match="unknown emergency class 'flood'"):
        rules.labels_for("flood")


def test_an_older_config_with_plural_class_names_still_loads() -> None:
    """``falls``/``fires`` (configs written before the one vocabulary) set the same classes,
    and the file schema accepts them too."""
    import jsonschema

    doc = {"classes": {"falls": {"threshold": 0.3}, "fires": {"labels": ["Fire alarm"]}}}
    settings = TriggerSettings.from_mapping(doc)
    assert settings.classes.fall.threshold == 0.3
    assert settings.classes.fall.labels == ("Thump, thud", "Thunk")  # kept from the defaults
    assert settings.classes.fire.labels == ("Fire alarm",)
    whole = {"classes": {"falls": {"labels": ["Thunk"], "threshold": 0.3}}}
    jsonschema.validate(whole, TriggerSettings.model_json_schema())


def test_config_file_holds_the_default_lists_and_asks_for_two_windows() -> None:
    doc = yaml.safe_load(CONFIG.read_text())
    shipped = TriggerSettings.from_mapping(doc["triggers"])
    for (name, tc), (_, default) in zip(
        shipped.classes.items(), TriggerSettings().classes.items(), strict=True
    ):
        assert tc.labels == default.labels, name
        assert tc.threshold == 0.5
        assert tc.min_windows == 2
    assert shipped.debounce_s == TriggerSettings().debounce_s


def test_consecutive_windows_rule() -> None:
    two = TriggerClass(labels=("Thump, thud",), threshold=0.5, min_windows=2)
    rules = TriggerRules(TriggerSettings(classes=TriggerClasses(fall=two)))
    quiet = [("Speech", 0.9)]
    thud = [("Thump, thud", 0.8)]
    # A stream at a 1 s hop: one stray window over threshold is not enough.
    assert rules.match(quiet, 4.0) is None
    assert rules.match(thud, 5.0) is None
    assert rules.match(quiet, 6.0) is None
    assert rules.match(thud, 7.0) is None
    assert rules.match(thud, 8.0) == ("fall", "Thump, thud", 0.8)
    # An isolated window (no window in the last max_hop_s) is judged on its own.
    assert rules.match(thud, 20.0) == ("fall", "Thump, thud", 0.8)


def test_best_label_over_threshold_wins() -> None:
    rules = TriggerRules()
    assert rules.match([("Speech", 0.9), ("Thunk", 0.4)], 0.0) is None
    hit = rules.match([("Speech", 0.9), ("Thunk", 0.6), ("Fire alarm", 0.8)], 1.0)
    assert hit == ("fire", "Fire alarm", 0.8)


def test_debounce_per_class() -> None:
    rules = TriggerRules(TriggerSettings(debounce_s=3.0))
    assert rules.match([("Thump, thud", 0.9)], 10.0) == ("fall", "Thump, thud", 0.9)
    # The same fall heard in the next overlapping windows: no second trigger.
    assert rules.match([("Thump, thud", 0.95)], 11.0) is None
    assert rules.match([("Thunk", 0.99)], 13.0) is None
    # Another class is not held back by the fall.
    assert rules.match([("Screaming", 0.7)], 12.0) == ("distress", "Screaming", 0.7)
    # After the debounce a new label fires again.
    assert rules.match([("Thunk", 0.8)], 13.1) == ("fall", "Thunk", 0.8)


def test_time_going_backwards_starts_a_new_clock() -> None:
    rules = TriggerRules()
    assert rules.match([("Fire alarm", 0.9)], 100.0) is not None
    assert rules.match([("Fire alarm", 0.9)], 0.5) is not None
    with pytest.raises(ValueError, match="finite"):
        rules.match([("Fire alarm", 0.9)], float("nan"))


def test_nan_scores_are_ignored() -> None:
    assert TriggerRules().match([("Thunk", float("nan"))], 0.0) is None


def test_custom_classes_and_thresholds() -> None:
    settings = TriggerSettings(
        classes=TriggerClasses(fire=TriggerClass(labels=("Fire alarm", "Alarm"), threshold=0.3))
    )
    rules = TriggerRules(settings)
    assert rules.match([("Alarm", 0.35)], 0.0) == ("fire", "Alarm", 0.35)


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"classes": {"flood": {"labels": ["Water"]}}}, "flood: unknown key"),
        ({"classes": {"falls": {"labels": "Thunk"}}}, "classes.fall.labels"),
        ({"classes": {"fall": {}, "falls": {}}}, "given twice"),
        ({"classes": {"falls": {"labels": []}}}, "at least one"),
        ({"classes": {"fires": {"threshold": 1.5}}}, "threshold"),
        ({"debounce_s": -1}, "debounce_s"),
        ({"debounce_s": "soon"}, "debounce_s"),
        ({"debounse_s": 3}, "debounse_s: unknown key"),
        ({"classes": {"falls": {"min_windows": 9}}}, "min_windows"),
        ({"max_hop_s": 0}, "max_hop_s"),
    ],
)
def test_bad_config_names_the_field(doc: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        TriggerSettings.from_mapping(doc)


def test_a_fall_in_a_stream_of_windows_triggers_once() -> None:
    """Slide a 4 s window at a 1 s hop over 10 s holding one fall: one trigger."""
    rate = 16000
    rng = np.random.default_rng(3)
    audio = mix_at(
        noise_floor(rate, 10.0, -50, rng),
        render_source("person_fall", rate, rng),
        int(4.5 * rate),
        -20.0,
    )
    bank, rules = DetectorBank(), TriggerRules()
    hits = []
    for start in range(0, 7):
        w = audio[start * rate : (start + 4) * rate, None]
        hit = rules.match(bank.classify(w, rate), float(start + 4))
        if hit:
            hits.append(hit)
    assert [h[0] for h in hits] == ["fall"]


def test_from_dict_accepts_an_empty_section() -> None:
    assert TriggerSettings.from_dict(None) == TriggerSettings()
    assert TriggerSettings.from_dict({"debounce_s": 5}).debounce_s == 5.0
    with pytest.raises(ValueError, match="mapping"):
        TriggerSettings.from_dict(["falls"])  # type: ignore[arg-type]

"""Which sound labels start an emergency search: per-class label lists and debounce.

The research triggers a search when the classifier's label is in a list tied to an
emergency class ("Thump, thud" or "Thunk" for falls, a smoke or fire alarm for
fires). Here each class has its label list and a score threshold, and a class that
fired is quiet for ``debounce_s`` seconds so that one fall (heard in several
overlapping windows) or one alarm cycle starts one search, not four.

A class may also ask for ``min_windows`` consecutive windows over its threshold
(a listening stream hears a sound in up to four 4 s windows at a 1 s hop: one
stray window of a syllable or a drum beat is not a fall). Windows count as
consecutive when they end at most ``max_hop_s`` apart; a window with none before
it that close (the simulator's listen steps, the first window of a stream) is
judged on its own.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Mapping
from typing import Any

import pydantic
from pydantic import Field

from interfaces.messages import EmergencyClass
from interfaces.validation import Document, StrictFloat, StrictInt, StrictStr, validate
from perception.classifier import LabelScores

CLASS_NAMES: tuple[str, ...] = (
    EmergencyClass.FALL,
    EmergencyClass.FIRE,
    EmergencyClass.DISTRESS,
)


class TriggerClass(Document):
    """The labels that mean one emergency class, and the score they need."""

    labels: tuple[StrictStr, ...] = Field(min_length=1, max_length=1000)
    """AudioSet display names that start this class's search."""
    threshold: StrictFloat = Field(default=0.5, ge=0.0, le=1.0)
    """The score a label needs."""
    min_windows: StrictInt = Field(default=1, ge=1, le=4)
    """Consecutive windows (ending at most ``max_hop_s`` apart) the class must be over
    its threshold in; an isolated window counts alone."""


def _legacy_names_in_schema(schema: dict[str, Any]) -> None:
    # Older configs name two classes in the plural: the schema accepts those keys too.
    props = schema.get("properties", {})
    for old, new in (("falls", "fall"), ("fires", "fire")):
        if new in props:
            props[old] = {
                "$ref": props[new]["$ref"],
                "description": f"older name of ``{new}`` (not both)",
            }


class TriggerClasses(Document):
    model_config = pydantic.ConfigDict(json_schema_extra=_legacy_names_in_schema)

    fall: TriggerClass = TriggerClass(labels=("Thump, thud", "Thunk"), threshold=0.5)
    fire: TriggerClass = TriggerClass(
        labels=("Smoke detector, smoke alarm", "Fire alarm", "Carbon monoxide detector"),
        threshold=0.5,
    )
    distress: TriggerClass = TriggerClass(
        labels=("Screaming", "Shout", "Yell", "Call for help"), threshold=0.5
    )

    @pydantic.model_validator(mode="before")
    @classmethod
    def _fill_from_defaults(cls, data: Any) -> Any:
        """A class given in part (only its ``threshold``) keeps its default labels; the
        plural names of older configs (``falls``, ``fires``) name the same classes."""
        if not isinstance(data, Mapping):
            return data
        out: dict[Any, Any] = {}
        for key, given in data.items():
            name = key
            if isinstance(key, str):
                # Not a class: rejected below as an unknown key, by its own name.
                with contextlib.suppress(ValueError):
                    name = str(EmergencyClass.parse(key))
            if name in out:
                raise ValueError(f"class {name!r} given twice (as {key!r} too)")
            out[name] = given
        for name, given in list(out.items()):
            field = cls.model_fields.get(name) if isinstance(name, str) else None
            if field is not None and isinstance(given, Mapping):
                out[name] = {**field.default.model_dump(), **given}
        return out

    def items(self) -> list[tuple[EmergencyClass, TriggerClass]]:
        return [(EmergencyClass(name), getattr(self, name)) for name in type(self).model_fields]


class TriggerSettings(Document):
    """``triggers:`` in config/triggers.yaml (or the robot config)."""

    classes: TriggerClasses = TriggerClasses()
    """Per emergency class: its labels and threshold (a class given replaces its defaults)."""
    debounce_s: StrictFloat = Field(default=4.5, ge=0.0, le=3600.0)
    """A class that fired is quiet this long: one fall heard in overlapping windows is one
    trigger."""
    max_hop_s: StrictFloat = Field(default=1.5, gt=0.0, le=3600.0)
    """Windows ending at most this far apart are consecutive (for ``min_windows``)."""

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any] | None, source: str = "triggers") -> TriggerSettings:
        """Same as :meth:`from_mapping`; ``None`` (an empty YAML section) gives the defaults."""
        return cls() if doc is None else cls.from_mapping(doc, source)

    @classmethod
    def from_mapping(cls, doc: Mapping[str, Any], source: str = "triggers") -> TriggerSettings:
        """Build from the ``triggers`` section of a YAML document (missing keys default).

        Raises :class:`~interfaces.validation.DocumentError` naming ``source`` and the key.
        """
        return validate(cls, doc, source)


class TriggersFile(Document):
    """``config/triggers.yaml``: the trigger settings under one ``triggers`` key."""

    triggers: TriggerSettings = TriggerSettings()


class TriggerRules:
    """Turns classifier output into at most one emergency trigger per call."""

    def __init__(self, settings: TriggerSettings | None = None) -> None:
        self.settings = settings or TriggerSettings()
        self._last_fired: dict[EmergencyClass, float] = {}
        self._last_t = -math.inf
        self._runs: dict[EmergencyClass, int] = {}
        self._need = {name: tc.min_windows for name, tc in self.settings.classes.items()}
        self._by_label: dict[str, list[tuple[EmergencyClass, float]]] = {}
        for name, tc in self.settings.classes.items():
            for label in tc.labels:
                self._by_label.setdefault(label, []).append((name, tc.threshold))

    def reset(self) -> None:
        """Forget past triggers (a new episode, a restarted clock)."""
        self._last_fired.clear()
        self._runs.clear()
        self._last_t = -math.inf

    def match(self, labels: LabelScores, t: float) -> tuple[EmergencyClass, str, float] | None:
        """The (emergency class, label, score) this window triggers at time ``t`` (s), or None.

        The best-scoring label over its class's threshold wins, once its class has
        been over threshold in ``min_windows`` consecutive windows. A class that fired
        ``debounce_s`` or less ago stays quiet (a 4 s window at a 1 s hop hears one
        sound in windows spanning 3 s); other classes may still fire. Time
        going backwards means a new clock: the debounce state is cleared.
        """
        if not math.isfinite(t):
            raise ValueError(f"trigger time must be finite, got {t}")
        if t < self._last_t:
            self.reset()
        isolated = t - self._last_t > self.settings.max_hop_s
        self._last_t = t
        # Best label over threshold per class in this window.
        over: dict[EmergencyClass, tuple[str, float]] = {}
        for label, score in labels:
            if not math.isfinite(score):
                continue
            for name, threshold in self._by_label.get(label, ()):
                if score >= threshold and (name not in over or score > over[name][1]):
                    over[name] = (label, float(score))
        for name in self._need:
            run = 1 if isolated else self._runs.get(name, 0) + 1
            self._runs[name] = run if name in over else 0
        best: tuple[EmergencyClass, str, float] | None = None
        for name, (label, score) in over.items():
            if not isolated and self._runs[name] < self._need[name]:
                continue
            last = self._last_fired.get(name)
            if last is not None and t - last <= self.settings.debounce_s:
                continue
            if best is None or score > best[2]:
                best = (name, label, score)
        if best is not None:
            self._last_fired[best[0]] = t
        return best

    def labels_for(self, emergency_class: str) -> tuple[str, ...]:
        """The labels configured for one class (ValueError for an unknown class)."""
        try:
            wanted: EmergencyClass | None = EmergencyClass.parse(emergency_class)
        except ValueError:
            wanted = None
        for name, tc in self.settings.classes.items():
            if name == wanted:
                return tc.labels
        raise ValueError(f"unknown emergency class {emergency_class!r}; use {CLASS_NAMES}")

    def emergency_labels(self) -> frozenset[str]:
        return frozenset(self._by_label)

"""Which sound labels start an emergency search: per-class label lists and debounce.

The research triggers a search when the classifier's label is in a list tied to an
emergency class ("Thump, thud" or "Thunk" for falls, a smoke or fire alarm for
fires). Here each class has its label list and a score threshold, and a class that
fired is quiet for ``debounce_s`` seconds so that one fall (heard in several
overlapping windows) or one alarm cycle starts one search, not four.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from interfaces.messages import EmergencyClass
from perception.classifier import LabelScores

CLASS_NAMES: tuple[str, ...] = (
    EmergencyClass.FALL,
    EmergencyClass.FIRE,
    EmergencyClass.DISTRESS,
)


@dataclass(frozen=True)
class TriggerClass:
    """The labels that mean one emergency class, and the score they need."""

    labels: tuple[str, ...]
    threshold: float = 0.5

    def __post_init__(self) -> None:
        if isinstance(self.labels, str) or not all(isinstance(x, str) for x in self.labels):
            raise ValueError(f"labels must be a list of label names, got {self.labels!r}")
        if not self.labels:
            raise ValueError("labels must name at least one label")
        object.__setattr__(self, "labels", tuple(self.labels))
        if not (0.0 <= self.threshold <= 1.0):
            raise ValueError(f"threshold must be in [0, 1], got {self.threshold}")


@dataclass(frozen=True)
class TriggerClasses:
    fall: TriggerClass = field(default_factory=lambda: TriggerClass(("Thump, thud", "Thunk"), 0.5))
    fire: TriggerClass = field(
        default_factory=lambda: TriggerClass(("Smoke detector, smoke alarm", "Fire alarm"), 0.5)
    )
    distress: TriggerClass = field(
        default_factory=lambda: TriggerClass(("Screaming", "Shout", "Yell"), 0.5)
    )

    def items(self) -> list[tuple[EmergencyClass, TriggerClass]]:
        return [(EmergencyClass(f.name), getattr(self, f.name)) for f in fields(self)]


@dataclass(frozen=True)
class TriggerSettings:
    """``triggers:`` in config/triggers.yaml."""

    classes: TriggerClasses = field(default_factory=TriggerClasses)
    debounce_s: float = 4.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.debounce_s) and self.debounce_s >= 0.0):
            raise ValueError(f"triggers.debounce_s must be >= 0 seconds, got {self.debounce_s}")

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any] | None) -> TriggerSettings:
        """Same as :meth:`from_mapping`; ``None`` (an empty YAML section) gives the defaults."""
        return cls() if doc is None else cls.from_mapping(doc)

    @classmethod
    def from_mapping(cls, doc: Mapping[str, Any]) -> TriggerSettings:
        """Build from the ``triggers`` section of a YAML document (missing keys default)."""
        if not isinstance(doc, Mapping):
            raise ValueError(f"triggers must be a mapping, got {type(doc).__name__}")
        unknown = set(doc) - {"classes", "debounce_s"}
        if unknown:
            raise ValueError(f"triggers: unknown keys {sorted(unknown)}")
        raw = doc.get("classes", {}) or {}
        if not isinstance(raw, Mapping):
            raise ValueError("triggers.classes must be a mapping of class name to settings")
        # Older configs name the classes in the plural (falls, fires): same classes.
        named: dict[str, tuple[str, Any]] = {}
        for key, item in raw.items():
            try:
                name: str = EmergencyClass.parse(str(key))
            except ValueError:
                name = ""
            if name not in CLASS_NAMES:
                raise ValueError(
                    f"triggers.classes: unknown class {key!r}; use {', '.join(CLASS_NAMES)}"
                )
            named[name] = (str(key), item)
        defaults = TriggerClasses()
        built: dict[str, TriggerClass] = {}
        for name in CLASS_NAMES:
            if name not in named:
                continue
            key, item = named[name]
            base = getattr(defaults, name)
            try:
                labels = item.get("labels", base.labels)
                if isinstance(labels, str):
                    raise ValueError(f"labels must be a list, got the string {labels!r}")
                built[name] = TriggerClass(
                    tuple(labels),
                    float(item.get("threshold", base.threshold)),
                )
            except (ValueError, TypeError, AttributeError) as exc:
                raise ValueError(f"triggers.classes.{key}: {exc}") from exc
        debounce = doc.get("debounce_s", 3.0)
        if not isinstance(debounce, int | float) or isinstance(debounce, bool):
            raise ValueError(f"triggers.debounce_s must be a number, got {debounce!r}")
        return cls(TriggerClasses(**built), float(debounce))


class TriggerRules:
    """Turns classifier output into at most one emergency trigger per call."""

    def __init__(self, settings: TriggerSettings | None = None) -> None:
        self.settings = settings or TriggerSettings()
        self._last_fired: dict[EmergencyClass, float] = {}
        self._last_t = -math.inf
        self._by_label: dict[str, list[tuple[EmergencyClass, float]]] = {}
        for name, tc in self.settings.classes.items():
            for label in tc.labels:
                self._by_label.setdefault(label, []).append((name, tc.threshold))

    def reset(self) -> None:
        """Forget past triggers (a new episode, a restarted clock)."""
        self._last_fired.clear()
        self._last_t = -math.inf

    def match(self, labels: LabelScores, t: float) -> tuple[EmergencyClass, str, float] | None:
        """The (emergency class, label, score) this window triggers at time ``t`` (s), or None.

        The best-scoring label over its class's threshold wins. A class that fired
        ``debounce_s`` or less ago stays quiet (a 4 s window at a 1 s hop hears one
        sound in windows spanning 3 s); other classes may still fire. Time
        going backwards means a new clock: the debounce state is cleared.
        """
        if not math.isfinite(t):
            raise ValueError(f"trigger time must be finite, got {t}")
        if t < self._last_t:
            self.reset()
        self._last_t = t
        best: tuple[EmergencyClass, str, float] | None = None
        for label, score in labels:
            if not math.isfinite(score):
                continue
            for name, threshold in self._by_label.get(label, ()):
                if score < threshold:
                    continue
                last = self._last_fired.get(name)
                if last is not None and t - last <= self.settings.debounce_s:
                    continue
                if best is None or score > best[2]:
                    best = (name, label, float(score))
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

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

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from perception.classifier import LabelScores

CLASS_NAMES: tuple[str, ...] = ("falls", "fires", "distress")


@dataclass(frozen=True)
class TriggerClass:
    """The labels that mean one emergency class, and the score they need."""

    labels: tuple[str, ...]
    threshold: float = 0.5
    min_windows: int = 1

    def __post_init__(self) -> None:
        if (
            isinstance(self.min_windows, bool)
            or not isinstance(self.min_windows, int)
            or not (1 <= self.min_windows <= 4)
        ):
            raise ValueError(f"min_windows must be an integer in 1..4, got {self.min_windows!r}")
        if isinstance(self.labels, str) or not all(isinstance(x, str) for x in self.labels):
            raise ValueError(f"labels must be a list of label names, got {self.labels!r}")
        if not self.labels:
            raise ValueError("labels must name at least one label")
        object.__setattr__(self, "labels", tuple(self.labels))
        if not (0.0 <= self.threshold <= 1.0):
            raise ValueError(f"threshold must be in [0, 1], got {self.threshold}")


@dataclass(frozen=True)
class TriggerClasses:
    falls: TriggerClass = field(default_factory=lambda: TriggerClass(("Thump, thud", "Thunk"), 0.5))
    fires: TriggerClass = field(
        default_factory=lambda: TriggerClass(
            ("Smoke detector, smoke alarm", "Fire alarm", "Carbon monoxide detector"), 0.5
        )
    )
    distress: TriggerClass = field(
        default_factory=lambda: TriggerClass(("Screaming", "Shout", "Yell", "Call for help"), 0.5)
    )

    def items(self) -> list[tuple[str, TriggerClass]]:
        return [(f.name, getattr(self, f.name)) for f in fields(self)]


@dataclass(frozen=True)
class TriggerSettings:
    """``triggers:`` in config/triggers.yaml."""

    classes: TriggerClasses = field(default_factory=TriggerClasses)
    debounce_s: float = 4.5
    max_hop_s: float = 1.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.debounce_s) and self.debounce_s >= 0.0):
            raise ValueError(f"triggers.debounce_s must be >= 0 seconds, got {self.debounce_s}")
        if not (math.isfinite(self.max_hop_s) and self.max_hop_s > 0.0):
            raise ValueError(f"triggers.max_hop_s must be > 0 seconds, got {self.max_hop_s}")

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any] | None) -> TriggerSettings:
        """Same as :meth:`from_mapping`; ``None`` (an empty YAML section) gives the defaults."""
        return cls() if doc is None else cls.from_mapping(doc)

    @classmethod
    def from_mapping(cls, doc: Mapping[str, Any]) -> TriggerSettings:
        """Build from the ``triggers`` section of a YAML document (missing keys default)."""
        if not isinstance(doc, Mapping):
            raise ValueError(f"triggers must be a mapping, got {type(doc).__name__}")
        unknown = set(doc) - {"classes", "debounce_s", "max_hop_s"}
        if unknown:
            raise ValueError(f"triggers: unknown keys {sorted(unknown)}")
        raw = doc.get("classes", {}) or {}
        if not isinstance(raw, Mapping):
            raise ValueError("triggers.classes must be a mapping of class name to settings")
        bad = set(raw) - set(CLASS_NAMES)
        if bad:
            raise ValueError(f"triggers.classes: unknown classes {sorted(bad)}; use {CLASS_NAMES}")
        defaults = TriggerClasses()
        built: dict[str, TriggerClass] = {}
        for name in CLASS_NAMES:
            item = raw.get(name)
            if item is None:
                continue
            base = getattr(defaults, name)
            try:
                labels = item.get("labels", base.labels)
                if isinstance(labels, str):
                    raise ValueError(f"labels must be a list, got the string {labels!r}")
                extra = set(item) - {"labels", "threshold", "min_windows"}
                if extra:
                    raise ValueError(f"unknown keys {sorted(extra)}")
                built[name] = TriggerClass(
                    tuple(labels),
                    float(item.get("threshold", base.threshold)),
                    item.get("min_windows", base.min_windows),
                )
            except (ValueError, TypeError, AttributeError) as exc:
                raise ValueError(f"triggers.classes.{name}: {exc}") from exc
        debounce = doc.get("debounce_s", 3.0)
        if not isinstance(debounce, int | float) or isinstance(debounce, bool):
            raise ValueError(f"triggers.debounce_s must be a number, got {debounce!r}")
        hop = doc.get("max_hop_s", 1.5)
        if not isinstance(hop, int | float) or isinstance(hop, bool):
            raise ValueError(f"triggers.max_hop_s must be a number, got {hop!r}")
        return cls(TriggerClasses(**built), float(debounce), float(hop))


class TriggerRules:
    """Turns classifier output into at most one emergency trigger per call."""

    def __init__(self, settings: TriggerSettings | None = None) -> None:
        self.settings = settings or TriggerSettings()
        self._last_fired: dict[str, float] = {}
        self._last_t = -math.inf
        self._runs: dict[str, int] = {}
        self._need = {name: tc.min_windows for name, tc in self.settings.classes.items()}
        self._by_label: dict[str, list[tuple[str, float]]] = {}
        for name, tc in self.settings.classes.items():
            for label in tc.labels:
                self._by_label.setdefault(label, []).append((name, tc.threshold))

    def reset(self) -> None:
        """Forget past triggers (a new episode, a restarted clock)."""
        self._last_fired.clear()
        self._runs.clear()
        self._last_t = -math.inf

    def match(self, labels: LabelScores, t: float) -> tuple[str, str, float] | None:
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
        over: dict[str, tuple[str, float]] = {}
        for label, score in labels:
            if not math.isfinite(score):
                continue
            for name, threshold in self._by_label.get(label, ()):
                if score >= threshold and (name not in over or score > over[name][1]):
                    over[name] = (label, float(score))
        for name in self._need:
            run = 1 if isolated else self._runs.get(name, 0) + 1
            self._runs[name] = run if name in over else 0
        best: tuple[str, str, float] | None = None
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
        for name, tc in self.settings.classes.items():
            if name == emergency_class:
                return tc.labels
        raise ValueError(f"unknown emergency class {emergency_class!r}; use {CLASS_NAMES}")

    def emergency_labels(self) -> frozenset[str]:
        return frozenset(self._by_label)

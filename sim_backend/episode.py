"""HomeEmergency episodes: plain, versioned records, one JSON object per line.

An episode names its scene, the robot's start pose, the time of day, the
(noisy) activity heatmap the agent is given, and the event: a fall or a fire,
an emergency (positive) or not (negative), where the sound comes from and how
it repeats. The same record and seed always give the same episode.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from interfaces.messages import EmergencyClass

EPISODE_FORMAT = "homeemergency-episode"
EPISODE_VERSION = 1

SourceKind = Literal["person", "box", "suitcase", "fire", "alarm"]
AudioPattern = Literal["aperiodic", "periodic", "semi_periodic"]

SOURCE_KINDS: tuple[str, ...] = ("person", "box", "suitcase", "fire", "alarm")
PATTERNS: tuple[str, ...] = ("aperiodic", "periodic", "semi_periodic")


class EpisodeError(ValueError):
    """An episode record is malformed; the message names the line and the field."""


@dataclass(frozen=True)
class Source:
    """What makes the sound. Positives: a fallen person or a fire at an object."""

    kind: str
    room: str
    position: tuple[float, float]
    # Footprint (w, d) and height of what the camera must see.
    size: tuple[float, float] = (1.7, 0.5)
    height: float = 0.3
    yaw: float = 0.0
    # For fires: the scene object burning.
    object_id: str = ""

    @property
    def is_emergency(self) -> bool:
        return self.kind in ("person", "fire")


@dataclass(frozen=True)
class AudioSpec:
    """The sound: which source signal plays, and when (in episode steps)."""

    sound: str
    pattern: str = "aperiodic"
    # Steps between repeats for periodic sounds.
    period_steps: int = 40
    # semi_periodic: the sound stops after this step ...
    stop_step: int | None = None
    # ... or from this step on further alarms sound from these positions.
    extra_positions: tuple[tuple[float, float], ...] = ()
    extra_from_step: int | None = None
    level_db: float = 0.0


@dataclass(frozen=True)
class Episode:
    id: str
    scene: str
    seed: int
    start: tuple[float, float, float]
    hour: float
    heatmap: dict[str, float]
    emergency_class: EmergencyClass
    positive: bool
    source: Source
    audio: AudioSpec
    step_budget: int = 500
    distractors: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        doc = {"format": EPISODE_FORMAT, "version": EPISODE_VERSION}
        doc.update(asdict(self))
        return doc

    def scene_path(self, base: Path) -> Path:
        p = Path(self.scene)
        return p if p.is_absolute() else (base / p)


def parse_episode(doc: Any, where: str = "episode") -> Episode:
    if not isinstance(doc, dict):
        raise EpisodeError(f"{where}: expected a JSON object")
    if doc.get("format") != EPISODE_FORMAT:
        raise EpisodeError(
            f"{where}.format: expected {EPISODE_FORMAT!r}, got {doc.get('format')!r}"
        )
    version = doc.get("version")
    if not isinstance(version, int) or version < 1:
        raise EpisodeError(f"{where}.version: expected a positive integer, got {version!r}")
    if version > EPISODE_VERSION:
        raise EpisodeError(
            f"{where}.version: {version} is newer than this program reads ({EPISODE_VERSION})"
        )
    eid = _str(doc, "id", where)
    scene = _str(doc, "scene", where)
    seed = _int(doc, "seed", where)
    start = _nums(doc.get("start"), 3, f"{where}.start")
    hour = _num(doc.get("hour"), f"{where}.hour")
    if not 0.0 <= hour < 24.0:
        raise EpisodeError(f"{where}.hour: expected 0 <= hour < 24, got {hour}")
    heat = doc.get("heatmap")
    if not isinstance(heat, dict) or not heat:
        raise EpisodeError(f"{where}.heatmap: expected a non-empty object room -> probability")
    heatmap = {}
    for k, v in heat.items():
        p = _num(v, f"{where}.heatmap.{k}")
        if p < 0:
            raise EpisodeError(f"{where}.heatmap.{k}: must not be negative, got {p}")
        heatmap[str(k)] = p
    try:
        # Files written before the one vocabulary say "falls"/"fires": the same classes.
        eclass = EmergencyClass.parse(_str(doc, "emergency_class", where))
    except ValueError as exc:
        raise EpisodeError(f"{where}.emergency_class: {exc}") from None
    if eclass not in (EmergencyClass.FALL, EmergencyClass.FIRE):
        raise EpisodeError(
            f"{where}.emergency_class: expected 'fall' or 'fire', got {eclass.value!r}"
        )
    positive = doc.get("positive")
    if not isinstance(positive, bool):
        raise EpisodeError(f"{where}.positive: expected true or false, got {positive!r}")
    sd = doc.get("source")
    if not isinstance(sd, dict):
        raise EpisodeError(f"{where}.source: expected an object")
    kind = _str(sd, "kind", f"{where}.source")
    if kind not in SOURCE_KINDS:
        raise EpisodeError(
            f"{where}.source.kind: expected one of {', '.join(SOURCE_KINDS)}, got {kind!r}"
        )
    source = Source(
        kind=kind,
        room=_str(sd, "room", f"{where}.source"),
        position=_nums(sd.get("position"), 2, f"{where}.source.position"),
        size=_nums(sd.get("size", [1.7, 0.5]), 2, f"{where}.source.size"),
        height=_num(sd.get("height", 0.3), f"{where}.source.height"),
        yaw=_num(sd.get("yaw", 0.0), f"{where}.source.yaw"),
        object_id=str(sd.get("object_id", "")),
    )
    if source.is_emergency != positive:
        raise EpisodeError(f"{where}.source.kind: {kind!r} does not match positive={positive}")
    ad = doc.get("audio")
    if not isinstance(ad, dict):
        raise EpisodeError(f"{where}.audio: expected an object")
    pattern = _str(ad, "pattern", f"{where}.audio")
    if pattern not in PATTERNS:
        raise EpisodeError(
            f"{where}.audio.pattern: expected one of {', '.join(PATTERNS)}, got {pattern!r}"
        )
    extra = ad.get("extra_positions", [])
    if not isinstance(extra, list):
        raise EpisodeError(f"{where}.audio.extra_positions: expected a list of [x, y]")
    audio = AudioSpec(
        sound=_str(ad, "sound", f"{where}.audio"),
        pattern=pattern,
        period_steps=_int(ad, "period_steps", f"{where}.audio", default=40, minimum=1),
        stop_step=_opt_int(ad, "stop_step", f"{where}.audio"),
        extra_positions=tuple(
            _nums(p, 2, f"{where}.audio.extra_positions[{i}]") for i, p in enumerate(extra)
        ),
        extra_from_step=_opt_int(ad, "extra_from_step", f"{where}.audio"),
        level_db=_num(ad.get("level_db", 0.0), f"{where}.audio.level_db"),
    )
    budget = _int(doc, "step_budget", where, default=500, minimum=1)
    distractors = doc.get("distractors", [])
    if not isinstance(distractors, list) or not all(isinstance(d, str) for d in distractors):
        raise EpisodeError(f"{where}.distractors: expected a list of sound names")
    meta = doc.get("meta", {})
    if not isinstance(meta, dict):
        raise EpisodeError(f"{where}.meta: expected an object")
    return Episode(
        eid,
        scene,
        seed,
        start,
        hour,
        heatmap,
        eclass,
        positive,
        source,
        audio,
        budget,
        tuple(distractors),
        meta,
    )


def load_episodes(path: str | Path) -> list[Episode]:
    """Read a JSON Lines file of episodes; errors name the file, line and field."""
    return list(iter_episodes(path))


def iter_episodes(path: str | Path) -> Iterator[Episode]:
    path = Path(path)
    try:
        fh = path.open(encoding="utf-8")
    except OSError as exc:
        raise EpisodeError(f"{path}: cannot read episode file ({exc.strerror})") from exc
    with fh:
        for n, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            try:
                doc = json.loads(line)
            except json.JSONDecodeError as exc:
                raise EpisodeError(f"{path}:{n}: not valid JSON ({exc.msg})") from exc
            yield parse_episode(doc, f"{path}:{n}")


def save_episodes(episodes: Iterable[Episode], path: str | Path) -> None:
    from interfaces.files import atomic_write_text

    text = "".join(json.dumps(e.to_json(), separators=(",", ":")) + "\n" for e in episodes)
    atomic_write_text(Path(path), text)


def _str(doc: dict[str, Any], key: str, where: str) -> str:
    v = doc.get(key)
    if not isinstance(v, str) or not v:
        raise EpisodeError(f"{where}.{key}: expected a non-empty string, got {v!r}")
    return v


def _num(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise EpisodeError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def _int(
    doc: dict[str, Any], key: str, where: str, default: int | None = None, minimum: int = 0
) -> int:
    v = doc.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise EpisodeError(f"{where}.{key}: expected an integer >= {minimum}, got {v!r}")
    return v


def _opt_int(doc: dict[str, Any], key: str, where: str) -> int | None:
    if doc.get(key) is None:
        return None
    return _int(doc, key, where)


def _nums(v: Any, n: int, where: str) -> Any:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise EpisodeError(f"{where}: expected a list of {n} numbers, got {v!r}")
    return tuple(_num(x, f"{where}[{i}]") for i, x in enumerate(v))

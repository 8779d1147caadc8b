"""HomeEmergency episodes: plain, versioned records, one JSON object per line.

An episode names its scene, the robot's start pose, the time of day, the
(noisy) activity heatmap the agent is given, and the event: a fall or a fire,
an emergency (positive) or not (negative), where the sound comes from and how
it repeats. The same record and seed always give the same episode.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic
from pydantic import AfterValidator, BeforeValidator, Field

from interfaces.documents import iter_json_lines
from interfaces.messages import EmergencyClass
from interfaces.validation import (
    Document,
    DocumentError,
    StrictBool,
    StrictFloat,
    StrictInt,
    StrictStr,
    excerpt,
    validate,
)
from sim_backend.scene import Scene
from sim_backend.sound_sources import SOURCE_KINDS as SOUND_NAMES

EPISODE_FORMAT = "homeemergency-episode"
EPISODE_VERSION = 1

SourceKind = Literal["person", "box", "suitcase", "fire", "alarm"]
AudioPattern = Literal["aperiodic", "periodic", "semi_periodic"]

SOURCE_KINDS: tuple[str, ...] = ("person", "box", "suitcase", "fire", "alarm")
PATTERNS: tuple[str, ...] = ("aperiodic", "periodic", "semi_periodic")


class EpisodeError(DocumentError):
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


# --- the file format ---------------------------------------------------------------

MAX_COORD = 10_000.0
MAX_EPISODE_BYTES = 256 * 1024 * 1024

Coordinate = Annotated[
    StrictFloat, Field(ge=-MAX_COORD, le=MAX_COORD, json_schema_extra={"unit": "m"})
]
Name = Annotated[StrictStr, Field(min_length=1, max_length=200)]
Step = Annotated[StrictInt, Field(ge=0, le=10_000_000)]


def _sound(name: str) -> str:
    if name not in SOUND_NAMES:
        raise ValueError(
            f"unknown sound {excerpt(name)} (expected one of: {', '.join(SOUND_NAMES)})"
        )
    return name


def _episode_class(value: Any) -> Any:
    # Files written before the one vocabulary say "falls"/"fires": the same classes.
    if isinstance(value, str):
        try:
            return str(EmergencyClass.parse(value))
        except ValueError:
            pass  # the Literal below names what is expected
    return value


EpisodeClass = Annotated[
    Literal["fall", "fire"],
    BeforeValidator(_episode_class),
    Field(json_schema_extra={"enum": ["fall", "fire", "falls", "fires"]}),
]


SoundName = Annotated[
    StrictStr, Field(json_schema_extra={"enum": list(SOUND_NAMES)}), AfterValidator(_sound)
]


class SourceDoc(Document):
    kind: Literal["person", "box", "suitcase", "fire", "alarm"]
    """What makes the sound; ``person`` and ``fire`` are emergencies (positives)."""
    room: Name
    position: tuple[Coordinate, Coordinate]
    size: tuple[
        Annotated[StrictFloat, Field(gt=0.0, le=100.0)],
        Annotated[StrictFloat, Field(gt=0.0, le=100.0)],
    ] = (1.7, 0.5)
    """Footprint [width, depth] the camera must see, metres."""
    height: StrictFloat = Field(default=0.3, ge=0.0, le=100.0, json_schema_extra={"unit": "m"})
    yaw: StrictFloat = Field(default=0.0, ge=-1000.0, le=1000.0)
    object_id: StrictStr = Field(default="", max_length=200)
    """For fires: the scene object burning."""


class AudioDoc(Document):
    sound: SoundName
    """The source signal (a sound kind of the simulator)."""
    pattern: Literal["aperiodic", "periodic", "semi_periodic"] = "aperiodic"
    period_steps: StrictInt = Field(default=40, ge=1, le=10_000_000)
    """Steps between repeats for periodic sounds."""
    stop_step: Step | None = None
    """semi_periodic: the sound stops after this step ..."""
    extra_positions: tuple[tuple[Coordinate, Coordinate], ...] = Field(default=(), max_length=1000)
    """... or from ``extra_from_step`` on further alarms sound from these positions."""
    extra_from_step: Step | None = None
    level_db: StrictFloat = Field(default=0.0, ge=-200.0, le=200.0)


class EpisodeFile(Document):
    """One line of an episode file (``homeemergency-episode``, JSON Lines)."""

    format: Literal["homeemergency-episode"]
    version: StrictInt
    """The format version (this program reads 1)."""
    id: Name
    scene: Annotated[StrictStr, Field(min_length=1, max_length=4096)]
    """The scene file, relative to the episode file's folder unless absolute."""
    seed: StrictInt = Field(ge=0, lt=2**63)
    start: tuple[Coordinate, Coordinate, Annotated[StrictFloat, Field(ge=-1000.0, le=1000.0)]]
    """The robot's start pose [x, y, yaw (rad)]."""
    hour: StrictFloat = Field(ge=0.0, lt=24.0)
    heatmap: dict[Name, Annotated[StrictFloat, Field(ge=0.0, le=1e6)]] = Field(
        min_length=1, max_length=10_000
    )
    """The (noisy) activity heatmap the agent is given: room → weight."""
    emergency_class: EpisodeClass
    """``fall`` or ``fire`` (``falls``/``fires`` in older files)."""
    positive: StrictBool
    source: SourceDoc
    audio: AudioDoc
    step_budget: StrictInt = Field(default=500, ge=1, le=10_000_000)
    distractors: tuple[SoundName, ...] = Field(default=(), max_length=1000)
    """Other sounds playing during the episode."""
    meta: dict[StrictStr, Any] = Field(default_factory=dict)
    """Free-form notes of the generator (household, activity …)."""

    @pydantic.field_validator("version")
    @classmethod
    def _readable_version(cls, value: int) -> int:
        if value < 1:
            raise ValueError(f"expected a positive integer, got {excerpt(value)}")
        if value > EPISODE_VERSION:
            raise ValueError(
                f"{excerpt(value)} is newer than this program reads ({EPISODE_VERSION})"
            )
        return value

    @pydantic.model_validator(mode="after")
    def _source_matches_positive(self) -> EpisodeFile:
        emergency = self.source.kind in ("person", "fire")
        if emergency != self.positive:
            raise ValueError(
                f"source.kind: {self.source.kind!r} does not match positive={self.positive}"
            )
        return self

    def to_episode(self) -> Episode:
        src, aud = self.source, self.audio
        return Episode(
            self.id,
            self.scene,
            self.seed,
            self.start,
            self.hour,
            dict(self.heatmap),
            EmergencyClass(self.emergency_class),
            self.positive,
            Source(src.kind, src.room, src.position, src.size, src.height, src.yaw, src.object_id),
            AudioSpec(
                aud.sound,
                aud.pattern,
                aud.period_steps,
                aud.stop_step,
                aud.extra_positions,
                aud.extra_from_step,
                aud.level_db,
            ),
            self.step_budget,
            self.distractors,
            dict(self.meta),
        )


def parse_episode(doc: Any, where: str = "episode") -> Episode:
    """Validate one decoded episode record; errors name ``where`` and the field."""
    try:
        return validate(EpisodeFile, doc, where).to_episode()
    except DocumentError as exc:
        raise EpisodeError(str(exc)) from None


def load_episodes(path: str | Path) -> list[Episode]:
    """Read a JSON Lines file of episodes; errors name the file, line and field."""
    return list(iter_episodes(path))


def iter_episodes(path: str | Path) -> Iterator[Episode]:
    path = Path(path)
    try:
        for n, doc in iter_json_lines(path, MAX_EPISODE_BYTES, "episode file"):
            yield parse_episode(doc, f"{path}:{n}")
    except EpisodeError:
        raise
    except DocumentError as exc:
        raise EpisodeError(str(exc)) from None


def save_episodes(episodes: Iterable[Episode], path: str | Path) -> None:
    from interfaces.files import atomic_write_text

    text = "".join(json.dumps(e.to_json(), separators=(",", ":")) + "\n" for e in episodes)
    atomic_write_text(Path(path), text)


def check_in_scene(episode: Episode, scene: Scene, where: str = "episode") -> None:
    """The episode's rooms, object and positions exist in its scene (EpisodeError if not).

    A file can be valid on its own and still name a room its home lacks; checked at
    load, this is one line instead of a failure in the middle of a run.
    """
    rooms = set(scene.room_ids)
    src = episode.source
    if src.room not in rooms:
        raise EpisodeError(
            f"{where}: source.room: unknown room {excerpt(src.room)} in {scene.name}"
        )
    for room in episode.heatmap:
        if room not in rooms:
            raise EpisodeError(f"{where}: heatmap: unknown room {excerpt(room)} in {scene.name}")
    if src.object_id and src.object_id not in {o.id for o in scene.objects}:
        raise EpisodeError(
            f"{where}: source.object_id: unknown object {excerpt(src.object_id)} in {scene.name}"
        )
    x0, y0, x1, y1 = scene.bounds()
    points = [("start", episode.start[:2]), ("source.position", src.position)]
    points += [
        (f"audio.extra_positions[{i}]", p) for i, p in enumerate(episode.audio.extra_positions)
    ]
    for name, (x, y) in points:
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            raise EpisodeError(f"{where}: {name}: ({x:g}, {y:g}) is outside {scene.name}")

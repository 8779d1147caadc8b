"""Scene files: the home a robot lives in, as users bring it.

A scene is one JSON document in metres, in a 2-D frame with x right and y up::

    {"format": "homeemergency-scene", "version": 1, "name": "...",
     "rooms":   [{"id": "kitchen", "type": "kitchen", "polygons": [[[x, y], ...]]}],
     "doors":   [{"id": "d0", "rooms": ["kitchen", "hallway"], "segment": [[x, y], [x, y]]}],
     "walls":   [{"segment": [[x, y], [x, y]], "thickness": 0.1}],          # optional
     "objects": [{"id": "stove_0", "category": "stove", "room": "kitchen",
                  "position": [x, y], "size": [w, d], "height": 0.9, "yaw": 0.0,
                  "traits": {"fire": 0.8}}]}

Reading validates everything against :class:`SceneFile` (a pydantic model: unknown
keys, non-finite or absurd numbers and unknown room types or object categories are
rejected) and raises :class:`SceneError` with one line naming the file and the field
(``home.json: rooms[2].polygons[0]: needs at least 3 points, got 2``).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic
from pydantic import AfterValidator, Field

from interfaces.documents import parse_json, read_text
from interfaces.validation import (
    Document,
    DocumentError,
    StrictFloat,
    StrictInt,
    StrictStr,
    excerpt,
    validate,
)
from world_model.traits import DEFAULT_TABLE, TableTraitProvider, normalise_category

SCENE_FORMAT = "homeemergency-scene"
SCENE_VERSION = 1
OUTSIDE = "outside"

ROOM_TYPES = (
    "kitchen",
    "living_room",
    "dining_room",
    "bedroom",
    "bathroom",
    "office",
    "hallway",
    "laundry",
    "other",
)

# Object categories a fire can plausibly start at (the episode generator's fire
# sources; also what pictures label).
FIRE_SOURCES: tuple[str, ...] = (
    "stove",
    "oven",
    "toaster",
    "skillet",
    "microwave",
    "kettle",
    "coffee_maker",
    "candle",
    "fireplace",
    "space_heater",
    "hair_dryer",
    "lamp",
    "computer",
    "tv",
)

Point = tuple[float, float]


class SceneError(DocumentError):
    """A scene file is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class Room:
    id: str
    type: str
    polygons: tuple[tuple[Point, ...], ...]

    def area(self) -> float:
        return sum(abs(_shoelace(p)) for p in self.polygons)

    def centroid(self) -> Point:
        total, cx, cy = 0.0, 0.0, 0.0
        for poly in self.polygons:
            a = _shoelace(poly)
            px, py = _polygon_centroid(poly, a)
            total += abs(a)
            cx += px * abs(a)
            cy += py * abs(a)
        return (cx / total, cy / total)

    def contains(self, x: float, y: float) -> bool:
        return any(_point_in_polygon(x, y, poly) for poly in self.polygons)


@dataclass(frozen=True)
class Door:
    id: str
    rooms: tuple[str, str]
    segment: tuple[Point, Point]

    @property
    def midpoint(self) -> Point:
        (x0, y0), (x1, y1) = self.segment
        return ((x0 + x1) / 2.0, (y0 + y1) / 2.0)

    @property
    def width(self) -> float:
        (x0, y0), (x1, y1) = self.segment
        return math.hypot(x1 - x0, y1 - y0)


@dataclass(frozen=True)
class Wall:
    segment: tuple[Point, Point]
    thickness: float = 0.1


@dataclass(frozen=True)
class SceneObject:
    id: str
    category: str
    room: str
    position: Point
    size: tuple[float, float]
    height: float
    yaw: float = 0.0
    traits: Mapping[str, float] = field(default_factory=dict)

    def footprint(self) -> tuple[Point, ...]:
        """Corners of the object's rotated footprint rectangle."""
        w, d = self.size[0] / 2.0, self.size[1] / 2.0
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        x, y = self.position
        return tuple(
            (x + c * dx - s * dy, y + s * dx + c * dy)
            for dx, dy in ((-w, -d), (w, -d), (w, d), (-w, d))
        )


@dataclass(frozen=True)
class Scene:
    name: str
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    objects: tuple[SceneObject, ...]
    walls: tuple[Wall, ...] = ()
    version: int = SCENE_VERSION

    def room(self, room_id: str) -> Room:
        for r in self.rooms:
            if r.id == room_id:
                return r
        raise KeyError(room_id)

    @property
    def room_ids(self) -> tuple[str, ...]:
        return tuple(r.id for r in self.rooms)

    def room_at(self, x: float, y: float) -> str | None:
        for r in self.rooms:
            if r.contains(x, y):
                return r.id
        return None

    def bounds(self) -> tuple[float, float, float, float]:
        xs = [p[0] for r in self.rooms for poly in r.polygons for p in poly]
        ys = [p[1] for r in self.rooms for poly in r.polygons for p in poly]
        return (min(xs), min(ys), max(xs), max(ys))

    def floor_area(self) -> float:
        return sum(r.area() for r in self.rooms)

    def to_json(self) -> dict[str, Any]:
        return {
            "format": SCENE_FORMAT,
            "version": self.version,
            "name": self.name,
            "units": "m",
            "rooms": [
                {
                    "id": r.id,
                    "type": r.type,
                    "polygons": [[list(p) for p in poly] for poly in r.polygons],
                }
                for r in self.rooms
            ],
            "doors": [
                {"id": d.id, "rooms": list(d.rooms), "segment": [list(p) for p in d.segment]}
                for d in self.doors
            ],
            "walls": [
                {"segment": [list(p) for p in w.segment], "thickness": w.thickness}
                for w in self.walls
            ],
            "objects": [
                {
                    "id": o.id,
                    "category": o.category,
                    "room": o.room,
                    "position": list(o.position),
                    "size": list(o.size),
                    "height": o.height,
                    "yaw": o.yaw,
                    **({"traits": dict(o.traits)} if o.traits else {}),
                }
                for o in self.objects
            ],
        }


# --- the file format ---------------------------------------------------------------

# Homes are metres across; anything past this is a typo or an attack (1e308, 2**63).
MAX_COORD = 10_000.0
# The maps are rasters (5 cm cells): a home this wide is 4000 cells a side.
MAX_EXTENT = 200.0
# Doors, walls and objects lie within the rooms' bounding box, give or take this.
MARGIN = 5.0
MAX_SCENE_BYTES = 64 * 1024 * 1024
MAX_ITEMS = 100_000

Coordinate = Annotated[
    StrictFloat, Field(ge=-MAX_COORD, le=MAX_COORD, json_schema_extra={"unit": "m"})
]
PointDoc = tuple[Coordinate, Coordinate]
Id = Annotated[StrictStr, Field(min_length=1, max_length=200)]
Probability = Annotated[
    StrictFloat, Field(ge=0.0, le=1.0, json_schema_extra={"expected": "a probability in [0, 1]"})
]


def _polygon(points: list[Point]) -> list[Point]:
    if len(points) < 3:
        raise ValueError(f"needs at least 3 points, got {len(points)}")
    if abs(_shoelace(points)) < 1e-6:
        raise ValueError("has zero area")
    return points


PolygonDoc = Annotated[list[PointDoc], Field(max_length=MAX_ITEMS), AfterValidator(_polygon)]


class RoomDoc(Document):
    id: Id
    """Unique room id; ``outside`` is reserved (a door to the outside names it)."""
    type: StrictStr = Field(json_schema_extra={"enum": list(ROOM_TYPES)})
    """One of the room types."""
    polygons: list[PolygonDoc] = Field(min_length=1, max_length=MAX_ITEMS)
    """The floor as one or more polygons of [x, y] points (at least 3, non-zero area)."""

    @pydantic.field_validator("id")
    @classmethod
    def _not_reserved(cls, value: str) -> str:
        if value == OUTSIDE:
            raise ValueError(f"{OUTSIDE!r} is reserved")
        return value

    @pydantic.field_validator("type")
    @classmethod
    def _known_type(cls, value: str) -> str:
        if value not in ROOM_TYPES:
            raise ValueError(f"{excerpt(value)} is not one of {', '.join(ROOM_TYPES)}")
        return value


class DoorDoc(Document):
    id: Id
    rooms: tuple[Id, Id]
    """The two rooms the door joins (or a room and ``outside``)."""
    segment: tuple[PointDoc, PointDoc]
    """The opening, from one jamb to the other (at least 0.5 m wide)."""

    @pydantic.field_validator("rooms")
    @classmethod
    def _two_rooms(cls, value: tuple[str, str]) -> tuple[str, str]:
        if value[0] == value[1]:
            raise ValueError(f"a door joins two different rooms, got {excerpt(value[0])} twice")
        return value

    @pydantic.field_validator("segment")
    @classmethod
    def _wide_enough(cls, value: tuple[Point, Point]) -> tuple[Point, Point]:
        (x0, y0), (x1, y1) = value
        width = math.hypot(x1 - x0, y1 - y0)
        if width < 0.5:
            raise ValueError(f"opening is {width:.2f} m wide, at least 0.5 m expected")
        return value


class WallDoc(Document):
    segment: tuple[PointDoc, PointDoc]
    thickness: StrictFloat = Field(default=0.1, gt=0.0, le=1.0, json_schema_extra={"unit": "m"})


class ObjectDoc(Document):
    id: Id
    category: StrictStr = Field(min_length=1, max_length=200)
    """An object category of the trait table (``config/traits.yaml``)."""
    room: Id
    position: PointDoc
    size: tuple[
        Annotated[StrictFloat, Field(gt=0.0, le=100.0)],
        Annotated[StrictFloat, Field(gt=0.0, le=100.0)],
    ]
    """Footprint [width, depth] in metres, both positive."""
    height: StrictFloat = Field(ge=0.0, le=100.0, json_schema_extra={"unit": "m"})
    yaw: StrictFloat = Field(default=0.0, ge=-1000.0, le=1000.0)
    """Radians."""
    traits: dict[StrictStr, Probability] = Field(default_factory=dict, max_length=100)
    """Per-object trait probabilities (``fire``, ``trip``, ``child_danger``), over the table's."""

    @pydantic.field_validator("category")
    @classmethod
    def _known_category(cls, value: str) -> str:
        known = known_categories()
        if normalise_category(value) not in known:
            raise ValueError(
                f"unknown object category {excerpt(value)} (not in the trait table "
                f"config/traits.yaml, e.g. {', '.join(sorted(known)[:4])}, …)"
            )
        return value


class SceneFile(Document):
    """A scene file (``homeemergency-scene``): the home a robot lives in, in metres."""

    format: Literal["homeemergency-scene"]
    version: StrictInt
    """The format version (this program reads 1)."""
    name: Id
    units: Literal["m"] = "m"
    rooms: list[RoomDoc] = Field(min_length=1, max_length=MAX_ITEMS)
    doors: list[DoorDoc] = Field(default_factory=list, max_length=MAX_ITEMS)
    walls: list[WallDoc] = Field(default_factory=list, max_length=MAX_ITEMS)
    """Optional extra walls (the room outlines already bound the floor)."""
    objects: list[ObjectDoc] = Field(default_factory=list, max_length=MAX_ITEMS)

    @pydantic.field_validator("version")
    @classmethod
    def _readable_version(cls, value: int) -> int:
        if value < 1:
            raise ValueError(f"expected a positive integer, got {excerpt(value)}")
        if value > SCENE_VERSION:
            raise ValueError(f"{excerpt(value)} is newer than this program reads ({SCENE_VERSION})")
        return value

    @pydantic.model_validator(mode="after")
    def _references(self) -> SceneFile:
        """Ids unique; doors and objects name rooms that exist (messages carry the path)."""
        for where, ids in (
            ("rooms", [r.id for r in self.rooms]),
            ("doors", [d.id for d in self.doors]),
            ("objects", [o.id for o in self.objects]),
        ):
            seen: set[str] = set()
            for i, x in enumerate(ids):
                if x in seen:
                    raise ValueError(f"{where}[{i}].id: duplicate id {excerpt(x)}")
                seen.add(x)
        xs = [p[0] for r in self.rooms for poly in r.polygons for p in poly]
        ys = [p[1] for r in self.rooms for poly in r.polygons for p in poly]
        x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
        if max(x1 - x0, y1 - y0) > MAX_EXTENT:
            raise ValueError(
                f"rooms: the home spans {x1 - x0:.0f} × {y1 - y0:.0f} m, "
                f"at most {MAX_EXTENT:.0f} m a side expected"
            )

        def outside(where: str, points: Sequence[Point]) -> None:
            for x, y in points:
                if not (x0 - MARGIN <= x <= x1 + MARGIN and y0 - MARGIN <= y <= y1 + MARGIN):
                    raise ValueError(
                        f"{where}: ({x:g}, {y:g}) is more than {MARGIN:g} m outside the rooms"
                    )

        for i, d in enumerate(self.doors):
            outside(f"doors[{i}].segment", d.segment)
        for i, w in enumerate(self.walls):
            outside(f"walls[{i}].segment", w.segment)
        for i, o in enumerate(self.objects):
            outside(f"objects[{i}].position", [o.position])
        rooms = {r.id for r in self.rooms}
        for i, d in enumerate(self.doors):
            for r in d.rooms:
                if r != OUTSIDE and r not in rooms:
                    raise ValueError(f"doors[{i}].rooms: unknown room {excerpt(r)}")
        for i, o in enumerate(self.objects):
            if o.room not in rooms:
                raise ValueError(f"objects[{i}].room: unknown room {excerpt(o.room)}")
        return self

    def to_scene(self) -> Scene:
        return Scene(
            self.name,
            tuple(Room(r.id, r.type, tuple(tuple(p) for p in r.polygons)) for r in self.rooms),
            tuple(Door(d.id, d.rooms, d.segment) for d in self.doors),
            tuple(
                SceneObject(
                    o.id, o.category, o.room, o.position, o.size, o.height, o.yaw, dict(o.traits)
                )
                for o in self.objects
            ),
            tuple(Wall(w.segment, w.thickness) for w in self.walls),
            self.version,
        )


@functools.cache
def known_categories() -> frozenset[str]:
    """Object categories a scene may use: those of the shipped trait table."""
    return frozenset(
        c for c in TableTraitProvider.from_yaml(DEFAULT_TABLE).categories if c != "default"
    )


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file; errors name the file and the field."""
    path = Path(path)
    try:
        doc = parse_json(read_text(path, MAX_SCENE_BYTES, "scene file"), str(path))
        return validate(SceneFile, doc, str(path)).to_scene()
    except DocumentError as exc:
        raise SceneError(str(exc)) from None


def save_scene(scene: Scene, path: str | Path) -> None:
    from interfaces.files import atomic_write_text

    atomic_write_text(Path(path), json.dumps(scene.to_json(), indent=1))


def parse_scene(doc: Any, source: str = "scene") -> Scene:
    """Validate a decoded scene document and build a :class:`Scene`."""
    try:
        return validate(SceneFile, doc, source).to_scene()
    except DocumentError as exc:
        raise SceneError(str(exc)) from None


# --- geometry ---------------------------------------------------------------------


def _shoelace(poly: Sequence[Point]) -> float:
    return 0.5 * sum(
        poly[i][0] * poly[(i + 1) % len(poly)][1] - poly[(i + 1) % len(poly)][0] * poly[i][1]
        for i in range(len(poly))
    )


def _polygon_centroid(poly: Sequence[Point], area: float) -> Point:
    cx = cy = 0.0
    n = len(poly)
    for i in range(n):
        x0, y0 = poly[i]
        x1, y1 = poly[(i + 1) % n]
        cross = x0 * y1 - x1 * y0
        cx += (x0 + x1) * cross
        cy += (y0 + y1) * cross
    return (cx / (6.0 * area), cy / (6.0 * area))


def _point_in_polygon(x: float, y: float, poly: Sequence[Point]) -> bool:
    inside = False
    n = len(poly)
    for i in range(n):
        x0, y0 = poly[i]
        x1, y1 = poly[(i + 1) % n]
        if (y0 > y) != (y1 > y):
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            if x < xc:
                inside = not inside
    return inside

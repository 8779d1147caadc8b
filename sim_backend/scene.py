"""Scene files: the home a robot lives in, as users bring it.

A scene is one JSON document in metres, in a 2-D frame with x right and y up::

    {"format": "homeemergency-scene", "version": 1, "name": "...",
     "rooms":   [{"id": "kitchen", "type": "kitchen", "polygons": [[[x, y], ...]]}],
     "doors":   [{"id": "d0", "rooms": ["kitchen", "hallway"], "segment": [[x, y], [x, y]]}],
     "walls":   [{"segment": [[x, y], [x, y]], "thickness": 0.1}],          # optional
     "objects": [{"id": "stove_0", "category": "stove", "room": "kitchen",
                  "position": [x, y], "size": [w, d], "height": 0.9, "yaw": 0.0,
                  "traits": {"fire": 0.8}}]}

Reading validates everything and raises :class:`SceneError` naming the field
(``rooms[2].polygons[0]: needs at least 3 points``), never a bare KeyError.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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


class SceneError(ValueError):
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


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file; errors name the file and the field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SceneError(f"{path}: cannot read scene file ({exc.strerror})") from exc
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(
            f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from exc
    try:
        return parse_scene(doc)
    except SceneError as exc:
        raise SceneError(f"{path}: {exc}") from exc


def save_scene(scene: Scene, path: str | Path) -> None:
    from interfaces.files import atomic_write_text

    atomic_write_text(Path(path), json.dumps(scene.to_json(), indent=1))


def parse_scene(doc: Any) -> Scene:
    """Validate a decoded scene document and build a :class:`Scene`."""
    if not isinstance(doc, dict):
        raise SceneError("top level: expected a JSON object")
    fmt = doc.get("format")
    if fmt != SCENE_FORMAT:
        raise SceneError(f"format: expected {SCENE_FORMAT!r}, got {fmt!r}")
    version = doc.get("version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise SceneError(f"version: expected an integer, got {version!r}")
    if version > SCENE_VERSION:
        raise SceneError(f"version: {version} is newer than this program reads ({SCENE_VERSION})")
    units = doc.get("units", "m")
    if units != "m":
        raise SceneError(f"units: only metres ('m') are supported, got {units!r}")
    name = _str(doc, "name", "name")

    rooms_doc = _list(doc, "rooms", "rooms")
    if not rooms_doc:
        raise SceneError("rooms: a scene needs at least one room")
    rooms: list[Room] = []
    for i, rd in enumerate(rooms_doc):
        where = f"rooms[{i}]"
        _obj(rd, where)
        rid = _str(rd, "id", f"{where}.id")
        if rid == OUTSIDE:
            raise SceneError(f"{where}.id: {OUTSIDE!r} is reserved")
        rtype = _str(rd, "type", f"{where}.type")
        if rtype not in ROOM_TYPES:
            raise SceneError(f"{where}.type: {rtype!r} is not one of {', '.join(ROOM_TYPES)}")
        polys_doc = _list(rd, "polygons", f"{where}.polygons")
        if not polys_doc:
            raise SceneError(f"{where}.polygons: needs at least one polygon")
        polys = []
        for j, pd in enumerate(polys_doc):
            poly = _points(pd, f"{where}.polygons[{j}]")
            if len(poly) < 3:
                raise SceneError(f"{where}.polygons[{j}]: needs at least 3 points, got {len(poly)}")
            if abs(_shoelace(poly)) < 1e-6:
                raise SceneError(f"{where}.polygons[{j}]: has zero area")
            polys.append(poly)
        rooms.append(Room(rid, rtype, tuple(polys)))
    _unique([r.id for r in rooms], "rooms")
    room_ids = {r.id for r in rooms}

    doors: list[Door] = []
    for i, dd in enumerate(_list(doc, "doors", "doors", default=[])):
        where = f"doors[{i}]"
        _obj(dd, where)
        did = _str(dd, "id", f"{where}.id")
        pair = _list(dd, "rooms", f"{where}.rooms")
        if len(pair) != 2 or not all(isinstance(p, str) for p in pair):
            raise SceneError(f"{where}.rooms: expected two room ids, got {pair!r}")
        for p in pair:
            if p != OUTSIDE and p not in room_ids:
                raise SceneError(f"{where}.rooms: unknown room {p!r}")
        if pair[0] == pair[1]:
            raise SceneError(
                f"{where}.rooms: a door joins two different rooms, got {pair[0]!r} twice"
            )
        seg = _points(dd.get("segment"), f"{where}.segment")
        if len(seg) != 2:
            raise SceneError(f"{where}.segment: expected two points, got {len(seg)}")
        door = Door(did, (pair[0], pair[1]), (seg[0], seg[1]))
        if door.width < 0.5:
            raise SceneError(
                f"{where}.segment: opening is {door.width:.2f} m wide, at least 0.5 m expected"
            )
        doors.append(door)
    _unique([d.id for d in doors], "doors")

    walls: list[Wall] = []
    for i, wd in enumerate(_list(doc, "walls", "walls", default=[])):
        where = f"walls[{i}]"
        _obj(wd, where)
        seg = _points(wd.get("segment"), f"{where}.segment")
        if len(seg) != 2:
            raise SceneError(f"{where}.segment: expected two points, got {len(seg)}")
        thickness = _num(wd.get("thickness", 0.1), f"{where}.thickness")
        if not 0.0 < thickness <= 1.0:
            raise SceneError(f"{where}.thickness: expected a value in (0, 1] m, got {thickness}")
        walls.append(Wall((seg[0], seg[1]), thickness))

    objects: list[SceneObject] = []
    for i, od in enumerate(_list(doc, "objects", "objects", default=[])):
        where = f"objects[{i}]"
        _obj(od, where)
        oid = _str(od, "id", f"{where}.id")
        category = _str(od, "category", f"{where}.category")
        room = _str(od, "room", f"{where}.room")
        if room not in room_ids:
            raise SceneError(f"{where}.room: unknown room {room!r}")
        pos = _points([od.get("position")], f"{where}.position")[0]
        size_pts = _points([od.get("size")], f"{where}.size")[0]
        if size_pts[0] <= 0 or size_pts[1] <= 0:
            raise SceneError(f"{where}.size: both sides must be positive, got {list(size_pts)}")
        height = _num(od.get("height"), f"{where}.height")
        if height < 0:
            raise SceneError(f"{where}.height: must not be negative, got {height}")
        yaw = _num(od.get("yaw", 0.0), f"{where}.yaw")
        traits_doc = od.get("traits", {})
        if not isinstance(traits_doc, dict):
            raise SceneError(f"{where}.traits: expected an object of trait -> probability")
        traits: dict[str, float] = {}
        for k, v in traits_doc.items():
            p = _num(v, f"{where}.traits.{k}")
            if not 0.0 <= p <= 1.0:
                raise SceneError(f"{where}.traits.{k}: expected a probability in [0, 1], got {p}")
            traits[str(k)] = p
        objects.append(SceneObject(oid, category, room, pos, size_pts, height, yaw, traits))
    _unique([o.id for o in objects], "objects")

    return Scene(name, tuple(rooms), tuple(doors), tuple(objects), tuple(walls), version)


# --- validation helpers -------------------------------------------------------


def _obj(value: Any, where: str) -> None:
    if not isinstance(value, dict):
        raise SceneError(f"{where}: expected a JSON object, got {type(value).__name__}")


def _str(doc: Mapping[str, Any], key: str, where: str) -> str:
    value = doc.get(key)
    if not isinstance(value, str) or not value:
        raise SceneError(f"{where}: expected a non-empty string, got {value!r}")
    return value


def _list(
    doc: Mapping[str, Any], key: str, where: str, default: list[Any] | None = None
) -> list[Any]:
    if key not in doc and default is not None:
        return default
    value = doc.get(key)
    if not isinstance(value, list):
        raise SceneError(f"{where}: expected a list, got {type(value).__name__}")
    return value


def _num(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SceneError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _points(value: Any, where: str) -> tuple[Point, ...]:
    if not isinstance(value, list):
        raise SceneError(f"{where}: expected a list of [x, y] points, got {type(value).__name__}")
    pts = []
    for k, p in enumerate(value):
        if not isinstance(p, Sequence) or isinstance(p, str) or len(p) != 2:
            raise SceneError(f"{where}[{k}]: expected [x, y], got {p!r}")
        pts.append((_num(p[0], f"{where}[{k}][0]"), _num(p[1], f"{where}[{k}][1]")))
    return tuple(pts)


def _unique(ids: list[str], where: str) -> None:
    seen: set[str] = set()
    for i, x in enumerate(ids):
        if x in seen:
            raise SceneError(f"{where}[{i}].id: duplicate id {x!r}")
        seen.add(x)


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

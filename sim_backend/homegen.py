"""Procedural single-floor homes for the HomeEmergency benchmark.

A home is a hallway with a strip of rooms on each side (strips of unequal
length give an L-shaped footprint), optionally closed at one end by a room that
spans the full depth. Every room opens onto the hallway; some neighbours get a
second door (kitchen–dining, bedroom–bathroom) so that the graph has loops.
Furniture stands against walls by room type, keeps door openings clear and never
overlaps; small appliances sit on counters, tables and stoves.

Each home is checked on the rasterised map a robot gets: a disc robot of radius
0.25 m must reach every room from every other, with at least 1.5 m² of free
floor in each. A home that fails is regenerated from a seed derived from the
original, so ``generate_home(seed)`` always returns the same valid home.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.ndimage as ndi

from sim_backend.raster import MIN_BLOCKING_HEIGHT, rasterize
from sim_backend.scene import OUTSIDE, Door, Room, Scene, SceneObject, save_scene

ROBOT_RADIUS = 0.25
# Homes are checked at the radius the planner keeps clear (robot plus its 5 cm margin).
CHECK_RADIUS = ROBOT_RADIUS + 0.05
MIN_FREE_AREA = 1.5  # m² of floor in each room where the robot's disc fits
RESOLUTION = 0.05
AREA_RANGE = (93.0, 140.0)
ROOM_COUNT_RANGE = (5, 10)
DOOR_WIDTH_RANGE = (0.8, 1.0)
DOOR_CORNER_GAP = 0.3  # door ends stay this far from room corners
_MAX_ATTEMPTS = 200

# Rooms per home (hallway included); mean 7.1, as in the research's scenes.
_ROOM_COUNT_P = {5: 0.10, 6: 0.25, 7: 0.30, 8: 0.20, 9: 0.10, 10: 0.05}
_EXTRA_TYPES = ("dining_room", "office", "bedroom", "bedroom", "bathroom")
_EXTRA_P = (0.25, 0.25, 0.20, 0.15, 0.15)
# Floor area (m²) drawn per room type before the whole plan is scaled to size.
_TYPE_AREA = {
    "kitchen": (10.0, 15.0),
    "living_room": (18.0, 26.0),
    "dining_room": (10.0, 14.0),
    "bedroom": (10.0, 15.0),
    "bathroom": (5.5, 8.0),
    "office": (8.0, 11.0),
}
_MIN_WIDTH = {"bathroom": 1.9, "office": 2.4}
_DEFAULT_MIN_WIDTH = 2.6
# Neighbours that often share a second door, with its probability.
_PAIR_DOOR_P = {
    frozenset(("kitchen", "dining_room")): 0.8,
    frozenset(("living_room", "dining_room")): 0.8,
    frozenset(("living_room", "kitchen")): 0.5,
    frozenset(("bedroom", "bathroom")): 0.4,
}


@dataclass(frozen=True)
class _Rect:
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    def overlaps(self, other: _Rect, gap: float = 0.0) -> bool:
        return not (
            self.x1 + gap <= other.x0
            or other.x1 + gap <= self.x0
            or self.y1 + gap <= other.y0
            or other.y1 + gap <= self.y0
        )

    def inside(self, other: _Rect, margin: float = 0.0) -> bool:
        return (
            self.x0 >= other.x0 + margin
            and self.y0 >= other.y0 + margin
            and self.x1 <= other.x1 - margin
            and self.y1 <= other.y1 - margin
        )


@dataclass(frozen=True)
class _Item:
    """A kind of furniture or appliance and how it is placed.

    ``size`` is (width along the wall, depth out from it). Modes: ``wall`` (back
    to a wall), ``opposite`` (wall facing the parent's), ``front`` (in front of
    the parent), ``on`` (on top of the parent), ``center``, ``around`` (chairs
    round the parent table), ``floor`` (anywhere, any yaw).
    """

    category: str
    size: tuple[float, float]
    height: float
    mode: str = "wall"
    parent: str = ""
    p: float = 1.0
    count: tuple[int, int] = (1, 1)
    required: bool = False


_CATALOGUE: dict[str, tuple[_Item, ...]] = {
    "kitchen": (
        _Item("counter", (2.4, 0.6), 0.9, required=True),
        _Item("stove", (0.76, 0.65), 0.9, required=True),
        _Item("fridge", (0.8, 0.75), 1.8, required=True),
        _Item("oven", (0.6, 0.6), 0.9, p=0.5),
        _Item("sink", (0.8, 0.6), 0.9, p=0.7),
        _Item("skillet", (0.3, 0.3), 0.08, "on", "stove", p=0.6),
        _Item("toaster", (0.3, 0.2), 0.2, "on", "counter", p=0.7),
        _Item("kettle", (0.2, 0.2), 0.25, "on", "counter", p=0.6),
        _Item("coffee_maker", (0.25, 0.3), 0.35, "on", "counter", p=0.5),
        _Item("microwave", (0.5, 0.4), 0.3, "on", "counter", p=0.6),
        _Item("shelf", (0.8, 0.35), 1.8, p=0.4),
    ),
    "dining_room": (
        _Item("dining_table", (1.6, 0.9), 0.75, "center", required=True),
        _Item("chair", (0.45, 0.45), 0.9, "around", "dining_table", count=(4, 4)),
        _Item("candle", (0.08, 0.08), 0.25, "on", "dining_table", p=0.5),
        _Item("shelf", (1.2, 0.45), 0.9, p=0.5),
        _Item("lamp", (0.35, 0.35), 1.6, p=0.4),
    ),
    "living_room": (
        _Item("sofa", (2.0, 0.9), 0.85, required=True),
        _Item("tv", (1.4, 0.4), 1.1, "opposite", "sofa", required=True),
        _Item("coffee_table", (1.1, 0.6), 0.45, "front", "sofa", p=0.8),
        _Item("rug", (2.0, 1.4), 0.01, "center", p=0.6),
        _Item("candle", (0.08, 0.08), 0.2, "on", "coffee_table", p=0.3),
        _Item("lamp", (0.4, 0.4), 1.6, p=0.8),
        _Item("bookshelf", (0.9, 0.35), 1.9, p=0.6),
        _Item("fireplace", (1.5, 0.5), 1.0, p=0.35),
        _Item("space_heater", (0.35, 0.25), 0.6, p=0.25),
    ),
    "bedroom": (
        _Item("bed", (1.5, 2.0), 0.6, required=True),
        _Item("nightstand", (0.45, 0.4), 0.55, count=(1, 2)),
        _Item("wardrobe", (1.2, 0.6), 2.0, p=0.8),
        _Item("lamp", (0.2, 0.2), 0.35, "on", "nightstand", p=0.6),
        _Item("clothes_pile", (0.6, 0.5), 0.25, "floor", p=0.4),
        _Item("suitcase", (0.45, 0.25), 0.7, p=0.3),
        _Item("box", (0.5, 0.4), 0.4, p=0.2),
        _Item("space_heater", (0.35, 0.25), 0.6, p=0.2),
        _Item("desk", (1.1, 0.55), 0.75, p=0.25),
        _Item("candle", (0.08, 0.08), 0.15, "on", "nightstand", p=0.15),
    ),
    "bathroom": (
        _Item("toilet", (0.4, 0.7), 0.75, required=True),
        _Item("sink", (0.6, 0.45), 0.85, required=True),
        _Item("bathtub", (1.7, 0.75), 0.55, p=0.6),
        _Item("hair_dryer", (0.25, 0.12), 0.12, "on", "sink", p=0.4),
        _Item("shelf", (0.6, 0.3), 1.5, p=0.4),
        _Item("clothes_pile", (0.5, 0.4), 0.2, "floor", p=0.2),
    ),
    "office": (
        _Item("desk", (1.4, 0.7), 0.75, required=True),
        _Item("office_chair", (0.6, 0.6), 1.0, "front", "desk", required=True),
        _Item("computer", (0.5, 0.25), 0.45, "on", "desk", p=0.9),
        _Item("bookshelf", (0.9, 0.35), 1.9, p=0.7),
        _Item("lamp", (0.35, 0.35), 1.6, p=0.4),
        _Item("box", (0.5, 0.4), 0.4, p=0.4),
        _Item("space_heater", (0.35, 0.25), 0.6, p=0.2),
    ),
    "hallway": (
        _Item("coat_stand", (0.45, 0.45), 1.8, p=0.7),
        _Item("shelf", (0.8, 0.3), 0.9, p=0.5),
        _Item("rug", (1.2, 0.7), 0.01, "center", p=0.4),
        _Item("box", (0.5, 0.4), 0.4, p=0.2),
    ),
}
# A kitchen in a home without a dining room gets a small table.
_KITCHEN_TABLE = (
    _Item("dining_table", (1.2, 0.8), 0.75, "center"),
    _Item("chair", (0.45, 0.45), 0.9, "around", "dining_table", count=(2, 2)),
)


def derive_seed(seed: int, *parts: object) -> int:
    """A 31-bit seed derived from ``seed`` and labels, stable across runs and platforms."""
    text = ":".join([str(seed), *(str(p) for p in parts)])
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little") & 0x7FFFFFFF


def generate_home(seed: int, name: str | None = None) -> Scene:
    """A valid procedural home; the same seed always gives the same home."""
    name = name if name is not None else f"home_{seed}"
    # The room count is drawn once, so retries do not bias it towards small homes.
    counts = list(_ROOM_COUNT_P)
    count_rng = np.random.default_rng(derive_seed(seed, "rooms"))
    n_rooms = int(count_rng.choice(counts, p=list(_ROOM_COUNT_P.values())))
    for attempt in range(_MAX_ATTEMPTS):
        rng = np.random.default_rng(derive_seed(seed, "home", attempt))
        scene = _try_home(rng, name, n_rooms)
        if scene is not None:
            return scene
    raise RuntimeError(f"seed {seed}: no valid home after {_MAX_ATTEMPTS} attempts")


def check_home(scene: Scene, radius: float = CHECK_RADIUS) -> list[str]:
    """Problems that make a home unusable for the benchmark (empty when it is fine).

    Every room needs ``MIN_FREE_AREA`` of floor where a disc of ``radius`` fits,
    all inside one connected free region, so every room reaches every other.
    """
    return [f"room {rid}: {msg}" for rid, msg in _room_problems(scene, radius).items()]


def _room_problems(scene: Scene, radius: float) -> dict[str, str]:
    grid = rasterize(scene, RESOLUTION)
    free = grid.free_for(radius)
    # 4-connected: a continuous path cannot squeeze diagonally between two blocked cells.
    labels, n = ndi.label(free)
    if n == 0:
        return {rid: "no free space for the robot" for rid in grid.room_ids}
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    main = labels == int(np.argmax(sizes))
    need = MIN_FREE_AREA / RESOLUTION**2
    problems = {}
    for i, rid in enumerate(grid.room_ids):
        cells = int(np.count_nonzero(main & (grid.room_index == i)))
        if cells < need:
            area = cells * RESOLUTION**2
            problems[rid] = f"{area:.2f} m² reachable for r={radius}, {MIN_FREE_AREA} m² needed"
    return problems


def generate_homes(
    count: int, seed: int, out_dir: str | Path, pictures: bool = False
) -> list[Path]:
    """Write ``home_XXX.json`` (and ``.png``) for ``count`` homes; return the JSON paths."""
    from tqdm import tqdm

    if count < 1:
        raise ValueError(f"count: expected at least 1 home, got {count}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in tqdm(range(count), desc="homes", unit="home", disable=count < 4):
        name = f"home_{i:03d}"
        scene = generate_home(derive_seed(seed, "scene", i), name)
        path = out / f"{name}.json"
        save_scene(scene, path)
        if pictures:
            from sim_backend.drawing import draw_home

            draw_home(scene, out / f"{name}.png", title=name)
        paths.append(path)
    return paths


# --- floor plan ---------------------------------------------------------------


@dataclass(frozen=True)
class _Plan:
    rooms: list[tuple[str, str, _Rect]]  # id, type, rectangle
    doors: list[tuple[str, str, tuple[tuple[float, float], tuple[float, float]]]]


_REFURNISH_TRIES = 8


def _try_home(rng: np.random.Generator, name: str, n_rooms: int) -> Scene | None:
    try:
        plan = _transform(_floor_plan(rng, n_rooms), rng)
    except _PlanError:
        return None
    rooms = tuple(Room(rid, rtype, (_corners(r),)) for rid, rtype, r in plan.rooms)
    doors = tuple(Door(f"d{i}", (a, b), seg) for i, (a, b, seg) in enumerate(plan.doors))
    has_dining = any(t == "dining_room" for _, t, _ in plan.rooms)
    rects = {rid: (rtype, rect) for rid, rtype, rect in plan.rooms}

    def furnish(rid: str, tries: int) -> list[SceneObject] | None:
        rtype, rect = rects[rid]
        items = _CATALOGUE[rtype]
        if rtype == "kitchen" and not has_dining:
            items = items + _KITCHEN_TABLE
        if tries >= _REFURNISH_TRIES // 2:
            # Later tries keep only what the room must have.
            items = tuple(i for i in items if i.required or (i.parent and i.mode == "on"))
        keepouts = [_door_keepout(d.segment, rect) for d in doors if rid in d.rooms]
        return _furnish(rng, rid, rect, items, keepouts)

    furniture: dict[str, list[SceneObject]] = {}
    for rid in rects:
        placed = furnish(rid, 0)
        if placed is None:
            return None
        furniture[rid] = placed
    # Rooms left without enough reachable floor are furnished again, then sparser.
    for tries in range(1, _REFURNISH_TRIES + 1):
        scene = _assemble(name, rooms, doors, furniture)
        bad = _room_problems(scene, CHECK_RADIUS)
        if not bad:
            return scene
        if tries == _REFURNISH_TRIES:
            return None
        for rid in bad:
            placed = furnish(rid, tries)
            if placed is None:
                return None
            furniture[rid] = placed
    return None


def _assemble(
    name: str,
    rooms: tuple[Room, ...],
    doors: tuple[Door, ...],
    furniture: dict[str, list[SceneObject]],
) -> Scene:
    """The scene with object ids numbered per category in room order (``stove_0``…)."""
    counters: dict[str, int] = {}
    objects = []
    for room in rooms:
        for obj in furniture[room.id]:
            n = counters.get(obj.category, 0)
            counters[obj.category] = n + 1
            objects.append(replace(obj, id=f"{obj.category}_{n}"))
    return Scene(name, rooms, doors, tuple(objects))


def _floor_plan(rng: np.random.Generator, n_rooms: int) -> _Plan:
    extras = rng.choice(len(_EXTRA_TYPES), size=n_rooms - 5, replace=False, p=_EXTRA_P)
    types = ["kitchen", "living_room", "bedroom", "bathroom"]
    types += [_EXTRA_TYPES[int(i)] for i in extras]
    end_room = bool(rng.random() < 0.5)
    # 1.45 m or more: an end door of 0.8 m keeps 0.3 m from the hallway's corners.
    hall_w = float(rng.uniform(1.45, 1.75))
    depth_b = float(rng.uniform(3.2, 4.6))
    depth_t = float(rng.uniform(3.2, 4.6))
    total_depth = depth_b + hall_w + depth_t

    strip_types = [t for t in types if not (end_room and t == "living_room")]
    order = [strip_types[int(i)] for i in rng.permutation(len(strip_types))]
    n_bottom = (len(order) + 1) // 2
    strips = (order[:n_bottom], order[n_bottom:])
    depths = (depth_b, depth_t)

    # Raw widths from type areas; then one scale t of room widths and depths (the
    # hallway keeps its width) brings the floor area to target: a t² + b t = A.
    widths = [[_raw_width(rng, t, d) for t in s] for s, d in zip(strips, depths, strict=True)]
    end_w = _raw_width(rng, "living_room", total_depth) if end_room else 0.0
    hall_len = max(sum(widths[0]), sum(widths[1]))
    a = sum(sum(w) * d for w, d in zip(widths, depths, strict=True)) + end_w * (depth_b + depth_t)
    b = (hall_len + end_w) * hall_w
    target = float(rng.uniform(AREA_RANGE[0] + 5.0, AREA_RANGE[1] - 5.0))
    scale = (-b + math.sqrt(b * b + 4.0 * a * target)) / (2.0 * a)
    depth_b, depth_t = depth_b * scale, depth_t * scale
    if not (2.8 <= depth_b <= 6.0 and 2.8 <= depth_t <= 6.0):
        raise _PlanError(f"strip depths {depth_b:.2f}, {depth_t:.2f} m out of range")
    total_depth = depth_b + hall_w + depth_t
    name_iter = iter(_room_ids(order))
    rooms: list[tuple[str, str, _Rect]] = []
    doors: list[tuple[str, str, tuple[tuple[float, float], tuple[float, float]]]] = []
    ys = ((0.0, depth_b), (depth_b + hall_w, total_depth))
    strip_rooms: list[list[tuple[str, str, _Rect]]] = [[], []]
    for side in (0, 1):
        x = 0.0
        for t, w in zip(strips[side], widths[side], strict=True):
            # Narrow rooms keep their minimum width; the area check below still holds.
            x1 = _cm(x + max(w * scale, _MIN_WIDTH.get(t, _DEFAULT_MIN_WIDTH)))
            rect = _Rect(x, _cm(ys[side][0]), x1, _cm(ys[side][1]))
            strip_rooms[side].append((next(name_iter), t, rect))
            x = x1
    hall_y0, hall_y1 = _cm(depth_b), _cm(depth_b + hall_w)
    hall_x1 = max(r[2].x1 for s in strip_rooms for r in s if s)
    hall = ("hallway", "hallway", _Rect(0.0, hall_y0, hall_x1, hall_y1))
    rooms.append(hall)
    for side in (0, 1):
        rooms.extend(strip_rooms[side])
        wall_y = hall_y0 if side == 0 else hall_y1
        for rid, _t, rect in strip_rooms[side]:
            doors.append((rid, "hallway", _door_on(rng, (rect.x0, wall_y), (rect.x1, wall_y))))
        row = strip_rooms[side]
        for (ra, ta, left), (rb, tb, _right) in zip(row, row[1:], strict=False):
            if rng.random() < _PAIR_DOOR_P.get(frozenset((ta, tb)), 0.0):
                doors.append((ra, rb, _door_on(rng, (left.x1, left.y0), (left.x1, left.y1))))
    living = next(r for r in rooms if r[1] == "living_room") if not end_room else None
    if end_room:
        ew = _cm(max(end_w * scale, 3.2))
        living = ("living_room", "living_room", _Rect(-ew, 0.0, 0.0, _cm(total_depth)))
        rooms.append(living)
        doors.append(("living_room", "hallway", _door_on(rng, (0.0, hall_y0), (0.0, hall_y1))))
        for side in (0, 1):
            rid, t, rect = strip_rooms[side][0]
            if rng.random() < (0.7 if t in ("kitchen", "dining_room") else 0.15):
                doors.append((rid, "living_room", _door_on(rng, (0.0, rect.y0), (0.0, rect.y1))))
    assert living is not None
    area = sum(r.area for _, _, r in rooms)
    if not AREA_RANGE[0] <= area <= AREA_RANGE[1]:
        raise _PlanError(f"floor area {area:.1f} m² out of range")
    # Front door: the living room's outer wall or the far end of the hallway.
    lr = living[2]
    front_room = "living_room"
    if end_room:
        front = _door_on(rng, (lr.x0, lr.y0), (lr.x0, lr.y1))
    elif rng.random() < 0.5:
        y = lr.y0 if lr.y0 == 0.0 else lr.y1
        front = _door_on(rng, (lr.x0, y), (lr.x1, y))
    else:
        front_room = "hallway"
        front = _door_on(rng, (hall_x1, hall_y0), (hall_x1, hall_y1))
    doors.append((front_room, OUTSIDE, front))
    return _Plan(rooms, doors)


def _raw_width(rng: np.random.Generator, rtype: str, depth: float) -> float:
    lo, hi = _TYPE_AREA[rtype]
    return max(float(rng.uniform(lo, hi)) / depth, _MIN_WIDTH.get(rtype, _DEFAULT_MIN_WIDTH))


def _room_ids(types: Sequence[str]) -> list[str]:
    """Ids for rooms of these types, in order: ``bedroom``, ``bedroom_2``…"""
    seen: dict[str, int] = {}
    ids = []
    for t in types:
        seen[t] = seen.get(t, 0) + 1
        ids.append(t if seen[t] == 1 else f"{t}_{seen[t]}")
    return ids


def _cm(v: float) -> float:
    return round(v, 2)


def _door_on(
    rng: np.random.Generator, a: tuple[float, float], b: tuple[float, float]
) -> tuple[tuple[float, float], tuple[float, float]]:
    """A door segment on the wall a→b, its ends clear of the corners."""
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    room = length - 2 * DOOR_CORNER_GAP
    width = min(round(float(rng.uniform(*DOOR_WIDTH_RANGE)), 2), math.floor(room * 100) / 100)
    if width < DOOR_WIDTH_RANGE[0]:
        raise _PlanError("wall too short for a door")
    start = DOOR_CORNER_GAP + float(rng.uniform(0.0, room - width))
    ux, uy = (b[0] - a[0]) / length, (b[1] - a[1]) / length
    s = round(start, 2)
    p0 = (_cm(a[0] + ux * s), _cm(a[1] + uy * s))
    p1 = (_cm(a[0] + ux * (s + width)), _cm(a[1] + uy * (s + width)))
    return (p0, p1)


class _PlanError(Exception):
    """A drawn plan cannot hold its doors; the caller draws another."""


def _transform(plan: _Plan, rng: np.random.Generator) -> _Plan:
    """Rotate by a multiple of 90°, maybe mirror, and move the plan to x, y >= 0."""
    turns = int(rng.integers(4))
    mirror = bool(rng.random() < 0.5)

    def f(p: tuple[float, float]) -> tuple[float, float]:
        x, y = (-p[0], p[1]) if mirror else p
        for _ in range(turns):
            x, y = -y, x
        return (x, y)

    pts = [f((x, y)) for _, _, r in plan.rooms for x, y in ((r.x0, r.y0), (r.x1, r.y1))]
    ox, oy = min(p[0] for p in pts), min(p[1] for p in pts)

    def g(p: tuple[float, float]) -> tuple[float, float]:
        x, y = f(p)
        return (_cm(x - ox) + 0.0, _cm(y - oy) + 0.0)

    rooms = []
    for rid, t, r in plan.rooms:
        (ax, ay), (bx, by) = g((r.x0, r.y0)), g((r.x1, r.y1))
        rooms.append((rid, t, _Rect(min(ax, bx), min(ay, by), max(ax, bx), max(ay, by))))
    doors = [(a, b, (g(s[0]), g(s[1]))) for a, b, s in plan.doors]
    return _Plan(rooms, doors)


def _corners(r: _Rect) -> tuple[tuple[float, float], ...]:
    return ((r.x0, r.y0), (r.x1, r.y0), (r.x1, r.y1), (r.x0, r.y1))


# --- furniture ----------------------------------------------------------------

_WALL_GAP = 0.08  # back of furniture to the room edge (half a wall plus a cell)
_GAP = 0.05  # between pieces of furniture
_DOOR_KEEPOUT = 1.0  # clear floor in front of each door


def _door_keepout(seg: tuple[tuple[float, float], tuple[float, float]], room: _Rect) -> _Rect:
    (ax, ay), (bx, by) = seg
    pad = 0.15
    if abs(ax - bx) < 1e-9:  # vertical door
        return _Rect(ax - _DOOR_KEEPOUT, min(ay, by) - pad, ax + _DOOR_KEEPOUT, max(ay, by) + pad)
    return _Rect(min(ax, bx) - pad, ay - _DOOR_KEEPOUT, max(ax, bx) + pad, ay + _DOOR_KEEPOUT)


@dataclass
class _Placed:
    obj: SceneObject
    box: _Rect
    wall: int  # index of the wall it backs onto, -1 if none
    children: list[_Rect]


# Inward normal of each wall of a rectangle: bottom, right, top, left; and the
# yaw that turns an object's front (local +y) to face it.
_WALL_YAW = (0.0, math.pi / 2, math.pi, -math.pi / 2)


def _box_for(x: float, y: float, size: tuple[float, float], yaw: float) -> _Rect:
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    hw = (size[0] * c + size[1] * s) / 2
    hd = (size[0] * s + size[1] * c) / 2
    return _Rect(x - hw, y - hd, x + hw, y + hd)


def _wall_pose(
    rng: np.random.Generator, room: _Rect, wall: int, size: tuple[float, float]
) -> tuple[float, float, float]:
    """Centre and yaw of an object of ``size`` with its back to ``wall``."""
    w, d = size
    off = _WALL_GAP + d / 2
    if wall in (0, 2):
        lo, hi = room.x0 + _WALL_GAP + w / 2, room.x1 - _WALL_GAP - w / 2
        t = float(rng.uniform(lo, hi)) if hi > lo else (lo + hi) / 2
        y = room.y0 + off if wall == 0 else room.y1 - off
        return (t, y, _WALL_YAW[wall])
    lo, hi = room.y0 + _WALL_GAP + w / 2, room.y1 - _WALL_GAP - w / 2
    t = float(rng.uniform(lo, hi)) if hi > lo else (lo + hi) / 2
    x = room.x1 - off if wall == 1 else room.x0 + off
    return (x, t, _WALL_YAW[wall])


def _furnish(
    rng: np.random.Generator,
    room_id: str,
    room: _Rect,
    items: Sequence[_Item],
    keepouts: list[_Rect],
) -> list[SceneObject] | None:
    placed: dict[str, _Placed] = {}
    blocking: list[_Rect] = []
    out: list[SceneObject] = []

    def fits(box: _Rect, blocks: bool) -> bool:
        if not box.inside(room, _WALL_GAP - 1e-6):
            return False
        if not blocks:
            return True
        return not any(box.overlaps(k) for k in keepouts) and not any(
            box.overlaps(b, _GAP) for b in blocking
        )

    def add(
        item: _Item, x: float, y: float, yaw: float, height: float, box: _Rect, wall: int
    ) -> None:
        obj = SceneObject(
            f"{item.category}_{len(out)}",
            item.category,
            room_id,
            (round(x, 3), round(y, 3)),
            item.size,
            round(height, 3),
            yaw,
        )
        out.append(obj)
        if item.mode != "on" and height >= MIN_BLOCKING_HEIGHT:
            blocking.append(box)
        placed.setdefault(item.category, _Placed(obj, box, wall, []))

    for item in items:
        if not (item.required or rng.random() < item.p):
            continue
        want = int(rng.integers(item.count[0], item.count[1] + 1))
        if item.parent and item.parent not in placed:
            if item.required:
                return None
            continue
        parent = placed.get(item.parent) if item.parent else None
        for k in range(want):
            pose = _find_pose(rng, item, room, parent, k, fits)
            if pose is None:
                if item.required:
                    return None
                break
            x, y, yaw, wall = pose
            height = item.height + (parent.obj.height if item.mode == "on" and parent else 0.0)
            box = _box_for(x, y, item.size, yaw)
            if item.mode == "on" and parent is not None:
                parent.children.append(box)
            add(item, x, y, yaw, height, box, wall)
    return out


def _find_pose(
    rng: np.random.Generator,
    item: _Item,
    room: _Rect,
    parent: _Placed | None,
    k: int,
    check: Callable[[_Rect, bool], bool],
) -> tuple[float, float, float, int] | None:
    blocks = item.height >= MIN_BLOCKING_HEIGHT
    for _ in range(60):
        wall = -1
        if item.mode in ("wall", "opposite"):
            if item.mode == "opposite" and parent is not None and parent.wall >= 0:
                wall = (parent.wall + 2) % 4
            else:
                wall = int(rng.integers(4))
            x, y, yaw = _wall_pose(rng, room, wall, item.size)
        elif item.mode == "front" and parent is not None:
            yaw = parent.obj.yaw
            gap = 0.35 if item.category == "coffee_table" else 0.06
            dist = parent.obj.size[1] / 2 + gap + item.size[1] / 2
            px, py = parent.obj.position
            x, y = px - math.sin(yaw) * dist, py + math.cos(yaw) * dist
            x += float(rng.uniform(-0.1, 0.1)) * math.cos(yaw)
            y += float(rng.uniform(-0.1, 0.1)) * math.sin(yaw)
        elif item.mode == "on" and parent is not None:
            pb = parent.box
            hw = _box_for(0.0, 0.0, item.size, parent.obj.yaw)
            lo_x, hi_x = pb.x0 - hw.x0 + 0.02, pb.x1 - hw.x1 - 0.02
            lo_y, hi_y = pb.y0 - hw.y0 + 0.02, pb.y1 - hw.y1 - 0.02
            if hi_x < lo_x or hi_y < lo_y:
                return None
            x, y = float(rng.uniform(lo_x, hi_x)), float(rng.uniform(lo_y, hi_y))
            yaw = parent.obj.yaw
            box = _box_for(x, y, item.size, yaw)
            if not any(box.overlaps(c, 0.02) for c in parent.children):
                return (x, y, yaw, -1)
            continue
        elif item.mode == "around" and parent is not None:
            # Chairs along the table's long sides, facing it.
            px, py = parent.obj.position
            tw, td = parent.obj.size
            side = 1 if k % 2 == 0 else -1
            along = (((k // 2) + 0.5) / max(1, (item.count[1] + 1) // 2) - 0.5) * tw
            yaw = parent.obj.yaw + (math.pi if side > 0 else 0.0)
            c, s = math.cos(parent.obj.yaw), math.sin(parent.obj.yaw)
            off = side * (td / 2 + item.size[1] / 2 + 0.06)
            x, y = px + c * along - s * off, py + s * along + c * off
            box = _box_for(x, y, item.size, yaw)
            return (x, y, yaw, -1) if check(box, blocks) else None
        elif item.mode == "center":
            yaw = 0.0 if (room.x1 - room.x0) >= (room.y1 - room.y0) else math.pi / 2
            cx, cy = (room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2
            x = cx + float(rng.uniform(-0.6, 0.6))
            y = cy + float(rng.uniform(-0.6, 0.6))
        else:  # floor: anywhere, any yaw
            yaw = round(float(rng.uniform(0.0, math.pi)), 3)
            x = float(rng.uniform(room.x0, room.x1))
            y = float(rng.uniform(room.y0, room.y1))
        box = _box_for(x, y, item.size, yaw)
        if item.mode == "center" and item.category == "dining_table":
            # Leave room for chairs on the long sides.
            grown = _box_for(x, y, (item.size[0] + 0.2, item.size[1] + 1.4), yaw)
            if not grown.inside(room, _WALL_GAP):
                continue
        if check(box, blocks):
            return (x, y, yaw, wall)
    return None

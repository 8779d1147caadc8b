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
from sim_backend.scene import OUTSIDE, Door, Room, Scene, SceneObject, Wall, save_scene

ROBOT_RADIUS = 0.25
# Homes are checked at the radius the planner keeps clear (robot plus its 5 cm margin).
CHECK_RADIUS = ROBOT_RADIUS + 0.05
MIN_FREE_AREA = 1.5  # m² of floor in each room where the robot's disc fits
RESOLUTION = 0.05
AREA_RANGE = (93.0, 140.0)
ROOM_COUNT_RANGE = (5, 10)
DOOR_WIDTH_RANGE = (0.7, 1.0)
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
        _Item("kitchen_island", (1.2, 0.8), 0.9, "center", p=0.3),
        _Item("trash_bin", (0.4, 0.35), 0.65, p=0.6),
    ),
    "dining_room": (
        _Item("dining_table", (1.6, 0.9), 0.75, "center", required=True),
        _Item("chair", (0.45, 0.45), 0.9, "around", "dining_table", count=(4, 4)),
        _Item("candle", (0.08, 0.08), 0.25, "on", "dining_table", p=0.5),
        _Item("shelf", (1.2, 0.45), 0.9, p=0.5),
        _Item("lamp", (0.35, 0.35), 1.6, p=0.4),
        _Item("sideboard", (1.5, 0.45), 0.9, p=0.5),
        _Item("plant", (0.4, 0.4), 1.2, p=0.5),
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
        _Item("armchair", (0.85, 0.85), 0.9, p=0.8, count=(1, 2)),
        _Item("side_table", (0.5, 0.5), 0.55, p=0.6),
        _Item("plant", (0.45, 0.45), 1.3, p=0.5),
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
        _Item("dresser", (1.0, 0.5), 1.0, p=0.7),
        _Item("chair", (0.45, 0.45), 0.9, p=0.3),
    ),
    "bathroom": (
        _Item("toilet", (0.4, 0.7), 0.75, required=True),
        _Item("sink", (0.6, 0.45), 0.85, required=True),
        _Item("bathtub", (1.7, 0.75), 0.55, p=0.6),
        _Item("hair_dryer", (0.25, 0.12), 0.12, "on", "sink", p=0.4),
        _Item("shelf", (0.6, 0.3), 1.5, p=0.4),
        _Item("clothes_pile", (0.5, 0.4), 0.2, "floor", p=0.2),
        _Item("laundry_basket", (0.45, 0.4), 0.6, p=0.5),
        _Item("cabinet", (0.6, 0.35), 0.9, p=0.4),
    ),
    "office": (
        _Item("desk", (1.4, 0.7), 0.75, required=True),
        _Item("office_chair", (0.6, 0.6), 1.0, "front", "desk", required=True),
        _Item("computer", (0.5, 0.25), 0.45, "on", "desk", p=0.9),
        _Item("bookshelf", (0.9, 0.35), 1.9, p=0.7),
        _Item("lamp", (0.35, 0.35), 1.6, p=0.4),
        _Item("box", (0.5, 0.4), 0.4, p=0.4),
        _Item("space_heater", (0.35, 0.25), 0.6, p=0.2),
        _Item("filing_cabinet", (0.5, 0.6), 1.3, p=0.5),
        _Item("armchair", (0.8, 0.8), 0.9, p=0.3),
    ),
    "hallway": (
        _Item("coat_stand", (0.45, 0.45), 1.8, p=0.7),
        _Item("shelf", (0.8, 0.3), 0.9, p=0.5),
        _Item("rug", (1.2, 0.7), 0.01, "center", p=0.4),
        _Item("box", (0.5, 0.4), 0.4, p=0.2),
        _Item("shoe_rack", (0.9, 0.35), 0.5, p=0.5),
        _Item("plant", (0.4, 0.4), 1.1, p=0.3),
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
_STUB_P = 0.7  # a large room gets a partial wall (an alcove, an L-shaped room)
_STUB_MIN_AREA = 11.0


def _wall_stubs(rng: np.random.Generator, plan: _Plan) -> list[tuple[str, Wall, _Rect]]:
    """Partial walls jutting into large rooms, clear of doors: L-shaped rooms and
    alcoves a look from the middle does not see into. (room, wall, furniture keep-out)."""
    out = []
    door_pts = [p for _, _, seg in plan.doors for p in (seg[0], seg[1], _mid(seg))]
    for rid, rtype, r in plan.rooms:
        if rtype == "hallway" or r.area < _STUB_MIN_AREA or rng.random() >= _STUB_P:
            continue
        w, h = r.x1 - r.x0, r.y1 - r.y0
        for _ in range(6):
            side = int(rng.integers(4))
            t = float(rng.uniform(0.35, 0.65))
            frac = float(rng.uniform(0.4, 0.6))
            if side in (0, 2):  # from the bottom or top wall, pointing in along y
                x = _cm(r.x0 + t * w)
                y0 = r.y0 if side == 0 else r.y1
                y1 = _cm(y0 + (frac * h if side == 0 else -frac * h))
                seg = ((x, y0), (x, y1))
            else:  # from the right or left wall, along x
                y = _cm(r.y0 + t * h)
                x0 = r.x1 if side == 1 else r.x0
                x1 = _cm(x0 + (-frac * w if side == 1 else frac * w))
                seg = ((x0, y), (x1, y))
            if min(_point_segment(p, seg) for p in door_pts) < 1.2:
                continue
            (ax, ay), (bx, by) = seg
            pad = 0.25  # no furniture right against the stub
            box = _Rect(min(ax, bx) - pad, min(ay, by) - pad, max(ax, bx) + pad, max(ay, by) + pad)
            out.append((rid, Wall(seg, 0.1), box))
            break
    return out


def _mid(seg: tuple[tuple[float, float], tuple[float, float]]) -> tuple[float, float]:
    return ((seg[0][0] + seg[1][0]) / 2, (seg[0][1] + seg[1][1]) / 2)


def _point_segment(
    p: tuple[float, float], seg: tuple[tuple[float, float], tuple[float, float]]
) -> float:
    (ax, ay), (bx, by) = seg
    dx, dy = bx - ax, by - ay
    n = dx * dx + dy * dy
    t = 0.0 if n == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / n))
    return math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy)


def _try_home(rng: np.random.Generator, name: str, n_rooms: int) -> Scene | None:
    try:
        plan = _transform(_floor_plan(rng, n_rooms), rng)
    except _PlanError:
        return None
    rooms = tuple(Room(rid, rtype, (_corners(r),)) for rid, rtype, r in plan.rooms)
    doors = tuple(Door(f"d{i}", (a, b), seg) for i, (a, b, seg) in enumerate(plan.doors))
    has_dining = any(t == "dining_room" for _, t, _ in plan.rooms)
    rects = {rid: (rtype, rect) for rid, rtype, rect in plan.rooms}
    stubs = _wall_stubs(rng, plan)

    def furnish(rid: str, tries: int) -> list[SceneObject] | None:
        rtype, rect = rects[rid]
        items = _CATALOGUE[rtype]
        if rtype == "kitchen" and not has_dining:
            items = items + _KITCHEN_TABLE
        if tries >= _REFURNISH_TRIES // 2:
            # Later tries keep only what the room must have.
            items = tuple(i for i in items if i.required or (i.parent and i.mode == "on"))
        keepouts = [_door_keepout(d.segment, rect) for d in doors if rid in d.rooms]
        keepouts += [box for r, _, box in stubs if r == rid]
        return _furnish(rng, rid, rect, items, keepouts)

    furniture: dict[str, list[SceneObject]] = {}
    for rid in rects:
        placed = furnish(rid, 0)
        if placed is None:
            return None
        furniture[rid] = placed
    # Rooms left without enough reachable floor are furnished again, then sparser.
    for tries in range(1, _REFURNISH_TRIES + 1):
        scene = _assemble(name, rooms, doors, furniture, tuple(w for _, w, _ in stubs))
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
    walls: tuple[Wall, ...] = (),
) -> Scene:
    """The scene with object ids numbered per category in room order (``stove_0``…)."""
    counters: dict[str, int] = {}
    objects = []
    for room in rooms:
        for obj in furniture[room.id]:
            n = counters.get(obj.category, 0)
            counters[obj.category] = n + 1
            objects.append(replace(obj, id=f"{obj.category}_{n}"))
    return Scene(name, rooms, doors, tuple(objects), walls)


# --- floor plan: layouts ------------------------------------------------------

# Layout styles and their shares: one corridor, two corridors (an L), or an open plan.
_STYLE_P = {"corridor": 0.45, "two_corridors": 0.25, "open_plan": 0.30}
_WIDE_RANGE = (1.4, 3.2)  # m: openings between living, kitchen and dining areas
_PUBLIC = ("living_room", "kitchen", "dining_room")
# Cost of a door between two room types (lower = more usual). The doors that make
# a home's tree are the cheapest spanning set plus noise, so most rooms open onto a
# corridor or the living room while some are reached only through another room.
_PAIR_COST = {
    frozenset(("hallway",)): 0.8,
    frozenset(("living_room", "kitchen")): 1.0,
    frozenset(("living_room", "dining_room")): 0.9,
    frozenset(("kitchen", "dining_room")): 0.8,
    frozenset(("bedroom", "bathroom")): 1.6,
    frozenset(("living_room", "office")): 1.8,
    frozenset(("living_room", "bedroom")): 2.6,
    frozenset(("bedroom", "office")): 2.6,
    frozenset(("bedroom",)): 3.5,
    frozenset(("dining_room", "office")): 2.8,
}
_OTHER_COST = 5.0
# A second door (a loop in the room graph) between types, with its probability.
_LOOP_P = {
    frozenset(("kitchen", "dining_room")): 0.6,
    frozenset(("living_room", "dining_room")): 0.5,
    frozenset(("living_room", "kitchen")): 0.4,
    frozenset(("bedroom", "bathroom")): 0.25,
    frozenset(("hallway", "living_room")): 0.4,
    frozenset(("hallway", "kitchen")): 0.3,
}


def _pair_cost(ta: str, tb: str) -> float:
    if "hallway" in (ta, tb):
        other = tb if ta == "hallway" else ta
        return 0.6 if other != "hallway" else 1.0
    return _PAIR_COST.get(frozenset((ta, tb)), _OTHER_COST)


def _types_for(rng: np.random.Generator, n_rooms: int) -> list[str]:
    extras = rng.choice(len(_EXTRA_TYPES), size=n_rooms - 4, replace=False, p=_EXTRA_P)
    return ["kitchen", "living_room", "bedroom", "bathroom"] + [
        _EXTRA_TYPES[int(i)] for i in extras
    ]


def _area(rng: np.random.Generator, rtype: str) -> float:
    lo, hi = _TYPE_AREA[rtype]
    return float(rng.uniform(lo, hi))


Box = tuple[str, float, float, float, float]  # type, x0, y0, x1, y1
# Rooms that may lie behind another, reached only through it (where the strip is deep).
_BACK_TYPES = ("bathroom", "office", "bedroom", "dining_room")
_BACK_P = 0.55


def _column_rooms(
    rng: np.random.Generator, rooms: list[str], x0: float, y_near: float, y_far: float
) -> tuple[list[Box], float]:
    """Rooms in a strip along x between y_near (the corridor side) and y_far: one per
    column, or a room behind another (reached through it) when the strip is deep."""
    depth = abs(y_far - y_near)
    sign = 1.0 if y_far > y_near else -1.0
    boxes: list[Box] = []
    x = x0
    todo = list(rooms)
    while todo:
        front = todo.pop(0)
        back = None
        deep = depth >= 4.4 and bool(todo) and todo[0] in _BACK_TYPES
        if deep and rng.random() < _BACK_P:
            back = todo.pop(0)
        if back is None:
            w = max(_area(rng, front) / depth, _MIN_WIDTH.get(front, _DEFAULT_MIN_WIDTH))
            ya, yb = sorted((y_near, y_far))
            boxes.append((front, x, ya, x + w, yb))
        else:
            af, ab = _area(rng, front), _area(rng, back)
            split = depth * af / (af + ab)
            split = min(max(split, 2.2), depth - 2.0)
            w = max((af + ab) / depth, _MIN_WIDTH.get(front, _DEFAULT_MIN_WIDTH))
            ym = y_near + sign * split
            ya, yb = sorted((y_near, ym))
            boxes.append((front, x, ya, x + w, yb))
            ya, yb = sorted((ym, y_far))
            boxes.append((back, x, ya, x + w, yb))
        x += w
    return boxes, x


def _stack(
    rng: np.random.Generator, rooms: list[str], x0: float, width: float | None, y0: float, y1: float
) -> tuple[list[Box], float]:
    """Rooms stacked along y in a block [x0, x0+width] × [y0, y1] (width from their area)."""
    depth = y1 - y0
    areas = [_area(rng, t) for t in rooms]
    w = width if width is not None else max(sum(areas) / depth, 2.8)
    boxes: list[Box] = []
    y = y0
    for i, (t, a) in enumerate(zip(rooms, areas, strict=True)):
        h = depth * a / sum(areas) if i < len(rooms) - 1 else y1 - y
        boxes.append((t, x0, y, x0 + w, y + h))
        y += h
    return boxes, x0 + w


def _layout(rng: np.random.Generator, n_rooms: int) -> tuple[str, list[Box]]:
    """Room rectangles (raw sizes, before scaling to the target area) and the style."""
    style = str(rng.choice(list(_STYLE_P), p=list(_STYLE_P.values())))
    if style == "open_plan":
        types = _types_for(rng, min(n_rooms, 9))
        public = [t for t in types if t in _PUBLIC]
        private = [t for t in types if t not in _PUBLIC]
        order = [private[int(i)] for i in rng.permutation(len(private))]
        depth = float(rng.uniform(7.0, 9.5))
        # Public rooms side by side along y (open to each other), private rooms in a
        # strip along x beside them, some behind others.
        pub_order = [public[int(i)] for i in rng.permutation(len(public))]
        boxes, x = _stack(rng, pub_order, 0.0, None, 0.0, depth)
        # Private rooms in two rows beside the public zone, maybe with a short
        # corridor between them (without it, rooms open onto each other).
        half = (len(order) + 1) // 2
        rows = (order[:half], order[half:])
        hall = float(rng.uniform(1.1, 1.4)) if rng.random() < 0.5 and rows[1] else 0.0
        y_split = float(rng.uniform(0.42, 0.58)) * (depth - hall)
        row_a, xa = _column_rooms(rng, rows[0], x, y_split, 0.0)
        row_b, xb = _column_rooms(rng, rows[1], x, y_split + hall, depth) if rows[1] else ([], x)
        end = max(xa, xb)
        for row, xe in ((row_a, xa), (row_b, xb)):
            for i, bx in enumerate(row):
                if abs(bx[3] - xe) < 1e-9 and xe < end:
                    row[i] = (bx[0], bx[1], bx[2], end, bx[4])
        if not row_b:
            row_a = [
                (bx[0], bx[1], bx[2], bx[3], depth) if bx[4] == y_split else bx for bx in row_a
            ]
        boxes += row_a + row_b
        if hall:
            boxes.append(("hallway", x, y_split, end, y_split + hall))
        return style, boxes
    n_halls = 2 if style == "two_corridors" else 1
    types = _types_for(rng, max(4, min(n_rooms - n_halls, 9)))
    hall_w = float(rng.uniform(1.2, 1.6))
    depth_b = float(rng.uniform(3.2, 5.6))
    depth_t = float(rng.uniform(3.2, 5.6))
    total = depth_b + hall_w + depth_t
    order = [types[int(i)] for i in rng.permutation(len(types))]
    wing: list[str] = []
    if style == "two_corridors":
        private = [t for t in order if t not in _PUBLIC]
        wing = private[: int(rng.integers(1, min(3, len(private)) + 1))]
        for t in wing:
            order.remove(t)
    # A living room (or kitchen) may close one end of the corridor at full depth.
    end_rooms: list[str] = []
    if rng.random() < 0.6:
        big = [t for t in order if t in _PUBLIC]
        end_rooms = big[: int(rng.integers(1, min(2, len(big)) + 1))]
        for t in end_rooms:
            order.remove(t)
    boxes = []
    x_start = 0.0
    if end_rooms:
        end_boxes, x_start = _stack(rng, end_rooms, 0.0, None, 0.0, total)
        boxes += end_boxes
    half = (len(order) + 1) // 2
    bottom, xb = _column_rooms(rng, order[:half], x_start, depth_b, 0.0)
    top, xt = _column_rooms(rng, order[half:], x_start, depth_b + hall_w, total)
    hall_end = max(xb, xt, x_start + 2.5)
    # The shorter strip's last column grows to the corridor's end.
    for strip, xe in ((bottom, xb), (top, xt)):
        for i, b in enumerate(strip):
            if abs(b[3] - xe) < 1e-9 and xe < hall_end:
                strip[i] = (b[0], b[1], b[2], hall_end, b[4])
    if not top or not bottom:
        raise _PlanError("a corridor with rooms on one side only")
    boxes += bottom + top
    boxes.append(("hallway", x_start, depth_b, hall_end, depth_b + hall_w))
    if wing:
        # A second corridor across the far end, with rooms beyond it: an L or T plan.
        w2 = float(rng.uniform(1.2, 1.5))
        boxes.append(("hallway", hall_end, 0.0, hall_end + w2, total))
        wing_boxes, _ = _stack(rng, wing, hall_end + w2, None, 0.0, total)
        boxes += wing_boxes
    return style, boxes


Seg = tuple[tuple[float, float], tuple[float, float]]


def _shared_wall(a: _Rect, b: _Rect) -> Seg | None:
    """The segment two rectangles share (None if they only touch at a corner or not at all)."""
    eps = 1e-6
    for xa, xb in ((a.x1, b.x0), (a.x0, b.x1)):
        if abs(xa - xb) < eps:
            lo, hi = max(a.y0, b.y0), min(a.y1, b.y1)
            if hi - lo > eps:
                return ((xa, lo), (xa, hi))
    for ya, yb in ((a.y1, b.y0), (a.y0, b.y1)):
        if abs(ya - yb) < eps:
            lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
            if hi - lo > eps:
                return ((lo, ya), (hi, ya))
    return None


def _outer_walls(r: _Rect, rects: list[_Rect]) -> list[Seg]:
    """Parts of a room's edges on the home's outline (no room on the other side)."""
    out = []
    for a, b in (
        ((r.x0, r.y0), (r.x1, r.y0)),
        ((r.x1, r.y0), (r.x1, r.y1)),
        ((r.x0, r.y1), (r.x1, r.y1)),
        ((r.x0, r.y0), (r.x0, r.y1)),
    ):
        probe_in = 0.05
        mx, my = (a[0] + b[0]) / 2, (a[1] + b[1]) / 2
        # Sample the edge: outer where the point just outside lies in no room.
        horizontal = abs(a[1] - b[1]) < 1e-9
        n = (
            (0.0, -1.0)
            if horizontal and a[1] == r.y0
            else (0.0, 1.0)
            if horizontal
            else ((-1.0, 0.0) if a[0] == r.x0 else (1.0, 0.0))
        )
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        ts = np.linspace(0.0, 1.0, max(2, int(length / 0.1) + 1))
        outer = []
        for t in ts:
            px = a[0] + (b[0] - a[0]) * t + n[0] * probe_in
            py = a[1] + (b[1] - a[1]) * t + n[1] * probe_in
            outer.append(not any(o.x0 < px < o.x1 and o.y0 < py < o.y1 for o in rects))
        # The longest run of outer samples.
        best, start = (0, 0), None
        for i, v in enumerate(outer + [False]):
            if v and start is None:
                start = i
            elif not v and start is not None:
                if i - start > best[1] - best[0]:
                    best = (start, i)
                start = None
        if best[1] - best[0] >= 2:
            t0, t1 = ts[best[0]], ts[best[1] - 1]
            out.append(
                (
                    (_cm(a[0] + (b[0] - a[0]) * t0), _cm(a[1] + (b[1] - a[1]) * t0)),
                    (_cm(a[0] + (b[0] - a[0]) * t1), _cm(a[1] + (b[1] - a[1]) * t1)),
                )
            )
        del mx, my
    return out


def _floor_plan(rng: np.random.Generator, n_rooms: int) -> _Plan:
    style, raw = _layout(rng, n_rooms)
    area = sum((b[3] - b[1]) * (b[4] - b[2]) for b in raw)
    target = float(rng.uniform(AREA_RANGE[0] + 4.0, AREA_RANGE[1] - 4.0))
    k = math.sqrt(target / area)
    boxes = [(t, _cm(x0 * k), _cm(y0 * k), _cm(x1 * k), _cm(y1 * k)) for t, x0, y0, x1, y1 in raw]
    ids = _room_ids([b[0] for b in boxes])
    rooms = [
        (rid, t, _Rect(x0, y0, x1, y1)) for rid, (t, x0, y0, x1, y1) in zip(ids, boxes, strict=True)
    ]
    for rid, t, r in rooms:
        short = min(r.x1 - r.x0, r.y1 - r.y0)
        need = 1.05 if t == "hallway" else _MIN_WIDTH.get(t, _DEFAULT_MIN_WIDTH) - 0.3
        if short < need:
            raise _PlanError(f"{rid} is {short:.2f} m wide")
    total = sum(r.area for _, _, r in rooms)
    if not AREA_RANGE[0] <= total <= AREA_RANGE[1]:
        raise _PlanError(f"floor area {total:.1f} m² out of range")
    # Candidate doors: walls two rooms share, long enough for a door clear of corners.
    n = len(rooms)
    walls: dict[tuple[int, int], Seg] = {}
    for i in range(n):
        for j in range(i + 1, n):
            seg = _shared_wall(rooms[i][2], rooms[j][2])
            if seg is not None and math.dist(*seg) >= DOOR_WIDTH_RANGE[0] + 2 * DOOR_CORNER_GAP:
                walls[(i, j)] = seg
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components, minimum_spanning_tree

    cost = np.zeros((n, n))
    for i, j in walls:
        cost[i, j] = _pair_cost(rooms[i][1], rooms[j][1]) + float(rng.uniform(0.0, 1.5))
    tree = minimum_spanning_tree(csr_matrix(cost)).toarray()
    ncomp, _ = connected_components(csr_matrix(cost + cost.T), directed=False)
    if ncomp != 1:
        raise _PlanError("rooms do not connect")
    pairs = [(i, j) for (i, j) in walls if tree[i, j] > 0 or tree[j, i] > 0]
    for i, j in walls:
        if (i, j) in pairs:
            continue
        p = _LOOP_P.get(frozenset((rooms[i][1], rooms[j][1])), 0.05)
        if rng.random() < p:
            pairs.append((i, j))
    wide_p = 0.8 if style == "open_plan" else 0.35
    doors: list[tuple[str, str, Seg]] = []
    for i, j in sorted(pairs):
        ta, tb = rooms[i][1], rooms[j][1]
        seg = walls[(i, j)]
        both_public = ta in _PUBLIC and tb in _PUBLIC
        hall_public = {ta, tb} & {"hallway"} and {ta, tb} & set(_PUBLIC)
        if (both_public and rng.random() < wide_p) or (hall_public and rng.random() < 0.2):
            doors.append((rooms[i][0], rooms[j][0], _opening_on(rng, *seg)))
        else:
            doors.append((rooms[i][0], rooms[j][0], _door_on(rng, *seg)))
    # The entrance: an outer wall of the hallway or the living room (or the kitchen).
    rects = [r for _, _, r in rooms]
    choices = [k for k, (_, t, _) in enumerate(rooms) if t in ("hallway", "living_room")]
    choices += [k for k, (_, t, _) in enumerate(rooms) if t == "kitchen"]
    for k in [choices[int(i)] for i in rng.permutation(len(choices))]:
        outer = [
            s
            for s in _outer_walls(rooms[k][2], rects)
            if math.dist(*s) >= DOOR_WIDTH_RANGE[0] + 2 * DOOR_CORNER_GAP
        ]
        if outer:
            seg = outer[int(rng.integers(len(outer)))]
            doors.append((rooms[k][0], OUTSIDE, _door_on(rng, *seg)))
            break
    else:
        raise _PlanError("no outer wall for the entrance")
    return _Plan(rooms, doors)


def _opening_on(rng: np.random.Generator, a: tuple[float, float], b: tuple[float, float]) -> Seg:
    """A wide opening on the wall a→b (up to the whole wall but its corners)."""
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    room = length - 2 * 0.1
    lo, hi = _WIDE_RANGE
    if room < lo:
        return _door_on(rng, a, b)
    width = (
        math.floor(min(float(rng.uniform(lo, hi)) if rng.random() < 0.6 else room, room) * 100)
        / 100
    )
    start = 0.1 + float(rng.uniform(0.0, max(0.0, room - width)))
    ux, uy = (b[0] - a[0]) / length, (b[1] - a[1]) / length
    s = round(start, 2)
    return (
        (_cm(a[0] + ux * s), _cm(a[1] + uy * s)),
        (_cm(a[0] + ux * (s + width)), _cm(a[1] + uy * (s + width))),
    )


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
    start = DOOR_CORNER_GAP + float(rng.uniform(0.0, max(0.0, room - width)))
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
_DOOR_KEEPOUT = 0.5  # clear floor in front of each door: enough to pass, as in furnished homes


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


# --- statistics ---------------------------------------------------------------

SCAN_STEPS = 24  # a 360° scan in 15° turns
FORWARD_M = 0.15


def _room_graph(scene: Scene) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {r.id: set() for r in scene.rooms}
    for d in scene.doors:
        a, b = d.rooms
        if OUTSIDE not in (a, b):
            graph[a].add(b)
            graph[b].add(a)
    return graph


def home_stats(scene: Scene, seed: int = 0) -> dict[str, float | int | str]:
    """What makes a home hard to search, without any agent.

    ``depth``: doors from the entrance room to the farthest room; ``rooms_behind``:
    rooms two or more doors from the entrance room; ``dead_ends``: rooms with one
    door; ``start_to_room``: median forward steps from random free spots to the
    rooms' most open spots; ``sweep_cost``: steps of a room sweep from the entrance
    (nearest unvisited room next, a 24-step scan in each).
    """
    graph = _room_graph(scene)
    entrance = next(
        (d.rooms[0] if d.rooms[1] == OUTSIDE else d.rooms[1])
        for d in scene.doors
        if OUTSIDE in d.rooms
    )
    depth = {entrance: 0}
    frontier = [entrance]
    while frontier:
        nxt = []
        for r in frontier:
            for n in sorted(graph[r]):
                if n not in depth:
                    depth[n] = depth[r] + 1
                    nxt.append(n)
        frontier = nxt
    doors = [len(graph[r.id]) for r in scene.rooms]
    grid = rasterize(scene, RESOLUTION)
    free = grid.free_for(ROBOT_RADIUS)
    clearance = grid.clearance()
    goals = {}
    labels, _ = ndi.label(free)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    free = labels == int(np.argmax(sizes))  # the floor the robot can reach
    for i, rid in enumerate(grid.room_ids):
        mask = (grid.room_index == i) & free
        if mask.any():
            cell = np.unravel_index(int(np.argmax(np.where(mask, clearance, -1.0))), mask.shape)
            goals[rid] = grid.to_world((int(cell[0]), int(cell[1])))
    fields = {rid: grid.distance_field(*xy, ROBOT_RADIUS)[0] for rid, xy in goals.items()}
    rng = np.random.default_rng(seed)
    cells = np.argwhere(free & np.isfinite(fields[entrance]))
    starts = cells[rng.integers(len(cells), size=20)]
    to_room = [float(fields[rid][tuple(c)]) for c in starts for rid in fields]
    to_room = [d for d in to_room if math.isfinite(d)]
    # Sweep: from the entrance room's spot, always to the nearest room not yet scanned.
    here, todo, length = entrance, set(goals) - {entrance}, 0.0
    while todo:
        x, y = goals[here]
        best = min(todo, key=lambda r: float(fields[r][grid.to_cell(x, y)]))
        length += float(fields[best][grid.to_cell(x, y)])
        here = best
        todo.discard(best)
    n_halls = sum(r.type == "hallway" for r in scene.rooms)
    return {
        "name": scene.name,
        "rooms": len(scene.rooms),
        "corridors": n_halls,
        "depth": max(depth.values()),
        "rooms_behind": sum(1 for d in depth.values() if d >= 2),
        "dead_ends": sum(1 for n in doors if n == 1),
        "two_door_rooms": sum(1 for n in doors if n >= 2),
        "doors_per_room": round(float(np.mean(doors)), 2),
        "openings": sum(1 for d in scene.doors if d.width > 1.0 + 1e-6),
        "area_m2": round(scene.floor_area(), 1),
        "start_to_room": int(round(float(np.median(to_room)) / FORWARD_M)) if to_room else -1,
        "sweep_cost": int(round(length / FORWARD_M)) + SCAN_STEPS * len(goals),
    }


def stats_table(scenes: Sequence[Scene]) -> str:
    """A Markdown table of :func:`home_stats`, one row a home and a mean row."""
    rows = [home_stats(s) for s in scenes]
    keys = [k for k in rows[0] if k != "name"]
    lines = ["| home | " + " | ".join(keys) + " |", "|" + "---|" * (len(keys) + 1)]
    for r in rows:
        lines.append(f"| {r['name']} | " + " | ".join(str(r[k]) for k in keys) + " |")
    means = [float(np.mean([float(r[k]) for r in rows])) for k in keys]
    lines.append("| **mean** | " + " | ".join(f"{m:.1f}" for m in means) + " |")
    return "\n".join(lines)

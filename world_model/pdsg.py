"""The probabilistic dynamic scene graph (P-DSG).

Layers, in order: rooms (``R0``…), places (``p0``…: free space), objects
(``O0``…: static things with semantic labels and traits) and agents (``a0``…:
people, pets). Edges within a layer (room–room through a door, place–place)
are kept apart from edges between layers (place→room, object→room). An agent's
edges to rooms are *probabilistic*: ``AgentNode.room_probs`` holds P(Ag | r),
refined as the robot learns the routine and checks rooms (paper §IV-A).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from interfaces.files import atomic_write_text
from world_model.maps import GridMap
from world_model.places import PlacesGraph

GRAPH_FORMAT = "homeemergency-pdsg"
GRAPH_VERSION = 1
LAYERS = ("rooms", "places", "objects", "agents")


class GraphFileError(ValueError):
    """A P-DSG file is unreadable, corrupted or from a newer version."""


@dataclass(frozen=True)
class RoomNode:
    symbol: str
    id: str
    type: str
    centroid: tuple[float, float]
    free_area: float


@dataclass(frozen=True)
class PlaceNode:
    symbol: str
    position: tuple[float, float]
    room: str
    door: tuple[str, str] | None = None


@dataclass(frozen=True)
class ObjectNode:
    symbol: str
    id: str
    category: str
    room: str
    position: tuple[float, float]
    size: tuple[float, float]
    height: float
    traits: dict[str, float] = field(default_factory=dict)
    # How the robot knows it: "observed" (seen during exploration) or "given" (scene file).
    source: str = "observed"


@dataclass
class AgentNode:
    """A dynamic agent; its room edges are probabilities, not facts."""

    symbol: str
    kind: str
    room_probs: dict[str, float]

    def normalise(self) -> None:
        total = sum(max(0.0, p) for p in self.room_probs.values())
        n = len(self.room_probs)
        for r in self.room_probs:
            self.room_probs[r] = max(0.0, self.room_probs[r]) / total if total > 0 else 1.0 / n


@dataclass(frozen=True)
class Edge:
    source: str
    target: str
    kind: str  # "door", "traversable", "in_room", "near_place"


@dataclass
class SceneGraph:
    rooms: list[RoomNode] = field(default_factory=list)
    places: list[PlaceNode] = field(default_factory=list)
    objects: list[ObjectNode] = field(default_factory=list)
    agents: list[AgentNode] = field(default_factory=list)
    intra_edges: list[Edge] = field(default_factory=list)
    inter_edges: list[Edge] = field(default_factory=list)

    @property
    def room_ids(self) -> tuple[str, ...]:
        return tuple(r.id for r in self.rooms)

    def room(self, room_id: str) -> RoomNode:
        for r in self.rooms:
            if r.id == room_id:
                return r
        raise KeyError(room_id)

    def person(self) -> AgentNode:
        for a in self.agents:
            if a.kind == "person":
                return a
        raise KeyError("the graph has no person agent")

    def objects_in(self, room_id: str) -> list[ObjectNode]:
        return [o for o in self.objects if o.room == room_id]

    # --- building -----------------------------------------------------------------

    @classmethod
    def build(
        cls,
        grid: GridMap,
        places: PlacesGraph,
        room_types: dict[str, str],
        objects: list[ObjectNode],
        heatmap: dict[str, float],
        doors: list[tuple[str, str]] | None = None,
    ) -> SceneGraph:
        """Rooms and places from the maps, the objects seen, and the person from the heatmap."""
        g = cls()
        free = grid.free_for(places.radius)
        cell_area = grid.resolution**2
        for i, rid in enumerate(grid.room_ids):
            mask = grid.room_index == i
            rows, cols = mask.nonzero()
            cx, cy = (
                grid.to_world((int(rows.mean()), int(cols.mean()))) if rows.size else (0.0, 0.0)
            )
            g.rooms.append(
                RoomNode(
                    f"R{i}",
                    rid,
                    room_types.get(rid, "other"),
                    (cx, cy),
                    float((mask & free).sum()) * cell_area,
                )
            )
        symbol_of_room = {r.id: r.symbol for r in g.rooms}
        for p in places.places:
            g.places.append(PlaceNode(p.symbol, (p.x, p.y), p.room, p.door))
            g.inter_edges.append(Edge(p.symbol, symbol_of_room[p.room], "in_room"))
        for a, b in places.edges.tolist():
            g.intra_edges.append(Edge(f"p{a}", f"p{b}", "traversable"))
        pairs = set(doors or [])
        pairs |= {tuple(sorted(p.door)) for p in places.places if p.door}  # type: ignore[misc]
        for a, b in sorted(pairs):
            if a in symbol_of_room and b in symbol_of_room:
                g.intra_edges.append(Edge(symbol_of_room[a], symbol_of_room[b], "door"))
        for k, o in enumerate(objects):
            obj = ObjectNode(
                f"O{k}",
                o.id,
                o.category,
                o.room,
                o.position,
                o.size,
                o.height,
                dict(o.traits),
                o.source,
            )
            g.objects.append(obj)
            g.inter_edges.append(Edge(obj.symbol, symbol_of_room.get(o.room, ""), "in_room"))
            near = places.nearest_place(*o.position)
            g.inter_edges.append(Edge(obj.symbol, near.symbol, "near_place"))
        person = AgentNode("a0", "person", {r: float(heatmap.get(r, 0.0)) for r in grid.room_ids})
        person.normalise()
        g.agents.append(person)
        return g

    # --- persistence --------------------------------------------------------------

    def to_json(self) -> dict[str, Any]:
        return {
            "format": GRAPH_FORMAT,
            "version": GRAPH_VERSION,
            "layers": list(LAYERS),
            "rooms": [asdict(r) for r in self.rooms],
            "places": [asdict(p) for p in self.places],
            "objects": [asdict(o) for o in self.objects],
            "agents": [asdict(a) for a in self.agents],
            "intra_edges": [asdict(e) for e in self.intra_edges],
            "inter_edges": [asdict(e) for e in self.inter_edges],
        }

    @classmethod
    def from_json(cls, doc: Any, where: str = "graph") -> SceneGraph:
        if not isinstance(doc, dict) or doc.get("format") != GRAPH_FORMAT:
            raise GraphFileError(f"{where}: not a {GRAPH_FORMAT} document")
        version = doc.get("version")
        if not isinstance(version, int) or version < 1:
            raise GraphFileError(f"{where}: version must be a positive integer, got {version!r}")
        if version > GRAPH_VERSION:
            raise GraphFileError(
                f"{where}: version {version} is newer than this program reads ({GRAPH_VERSION})"
            )
        try:
            return cls(
                rooms=[
                    RoomNode(
                        r["symbol"], r["id"], r["type"], tuple(r["centroid"]), float(r["free_area"])
                    )
                    for r in doc["rooms"]
                ],
                places=[
                    PlaceNode(
                        p["symbol"],
                        tuple(p["position"]),
                        p["room"],
                        tuple(p["door"]) if p.get("door") else None,
                    )
                    for p in doc["places"]
                ],
                objects=[
                    ObjectNode(
                        o["symbol"],
                        o["id"],
                        o["category"],
                        o["room"],
                        tuple(o["position"]),
                        tuple(o["size"]),
                        float(o["height"]),
                        {k: float(v) for k, v in o.get("traits", {}).items()},
                        o.get("source", "observed"),
                    )
                    for o in doc["objects"]
                ],
                agents=[
                    AgentNode(
                        a["symbol"], a["kind"], {k: float(v) for k, v in a["room_probs"].items()}
                    )
                    for a in doc["agents"]
                ],
                intra_edges=[Edge(e["source"], e["target"], e["kind"]) for e in doc["intra_edges"]],
                inter_edges=[Edge(e["source"], e["target"], e["kind"]) for e in doc["inter_edges"]],
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise GraphFileError(f"{where}: malformed field ({type(exc).__name__}: {exc})") from exc

    def save(self, path: str | Path) -> None:
        """Write atomically, keeping the previous good file as ``<name>.bak``."""
        path = Path(path)
        if path.exists():
            try:
                SceneGraph.load(path)
                atomic_write_text(
                    path.with_suffix(path.suffix + ".bak"), path.read_text(encoding="utf-8")
                )
            except GraphFileError:
                pass  # never let a corrupt file replace the last good backup
        atomic_write_text(path, json.dumps(self.to_json(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> SceneGraph:
        path = Path(path)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise GraphFileError(f"{path}: cannot read ({exc.strerror})") from exc
        except json.JSONDecodeError as exc:
            raise GraphFileError(
                f"{path}: corrupted (not JSON: {exc.msg} at line {exc.lineno})"
            ) from exc
        except UnicodeDecodeError as exc:
            raise GraphFileError(f"{path}: corrupted (not UTF-8 text at byte {exc.start})") from exc
        return cls.from_json(doc, str(path))

    @classmethod
    def load_or_backup(cls, path: str | Path) -> SceneGraph:
        """Load ``path``; if it is corrupted, fall back to the last good ``.bak`` copy."""
        path = Path(path)
        try:
            return cls.load(path)
        except GraphFileError as first:
            backup = path.with_suffix(path.suffix + ".bak")
            if backup.exists():
                return cls.load(backup)
            raise first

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
from typing import Annotated, Any, Literal

import pydantic
from pydantic import Field

from interfaces.documents import MiB, parse_json, read_text
from interfaces.files import atomic_write_text
from interfaces.validation import (
    Document,
    DocumentError,
    StrictFloat,
    StrictInt,
    StrictStr,
    excerpt,
    validate,
)
from world_model.maps import GridMap
from world_model.places import PlacesGraph

GRAPH_FORMAT = "homeemergency-pdsg"
GRAPH_VERSION = 1
LAYERS = ("rooms", "places", "objects", "agents")


class GraphFileError(DocumentError):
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
        """Validate a decoded P-DSG document (:class:`GraphFile`) and build the graph."""
        if not isinstance(doc, dict) or doc.get("format") != GRAPH_FORMAT:
            raise GraphFileError(f"{where}: not a {GRAPH_FORMAT} document")
        try:
            return validate(GraphFile, doc, where).to_graph()
        except DocumentError as exc:
            raise GraphFileError(str(exc)) from None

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
            text = read_text(path, MAX_GRAPH_BYTES, "P-DSG file")
        except DocumentError as exc:
            message = str(exc)
            if "not UTF-8" in message or "larger than" in message:
                message = f"{path}: corrupted ({message.removeprefix(f'{path}: ')})"
            raise GraphFileError(message) from None
        try:
            doc = parse_json(text, str(path))
        except DocumentError as exc:
            raise GraphFileError(
                f"{path}: corrupted ({str(exc).removeprefix(f'{path}: ')})"
            ) from None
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


# --- the file format ---------------------------------------------------------------

MAX_GRAPH_BYTES = 256 * MiB
MAX_COORD = 10_000.0
MAX_NODES = 1_000_000

Coordinate = Annotated[
    StrictFloat, Field(ge=-MAX_COORD, le=MAX_COORD, json_schema_extra={"unit": "m"})
]
Point = tuple[Coordinate, Coordinate]
Symbol = Annotated[StrictStr, Field(min_length=1, max_length=64)]
Name = Annotated[StrictStr, Field(max_length=200)]
Probability = Annotated[
    StrictFloat, Field(ge=0.0, le=1.0, json_schema_extra={"expected": "a probability in [0, 1]"})
]
Size = Annotated[StrictFloat, Field(ge=0.0, le=100.0)]


class RoomNodeDoc(Document):
    symbol: Symbol
    """``R0``, ``R1`` …"""
    id: Name
    type: Name
    centroid: Point
    free_area: StrictFloat = Field(ge=0.0, le=1e8)
    """Square metres the robot can reach."""


class PlaceNodeDoc(Document):
    symbol: Symbol
    """``p0``, ``p1`` …"""
    position: Point
    room: Name
    door: tuple[Name, Name] | None = None
    """The two rooms, for a place in a doorway."""


class ObjectNodeDoc(Document):
    symbol: Symbol
    """``O0``, ``O1`` …"""
    id: Name
    category: Name
    room: Name
    position: Point
    size: tuple[Size, Size]
    height: Size
    traits: dict[Name, Probability] = Field(default_factory=dict, max_length=100)
    source: Literal["observed", "given"] = "observed"
    """``observed`` (seen during exploration) or ``given`` (from a scene file)."""


class AgentNodeDoc(Document):
    symbol: Symbol
    """``a0`` …"""
    kind: Name
    room_probs: dict[Name, Annotated[StrictFloat, Field(ge=0.0, le=1e6)]] = Field(
        max_length=MAX_NODES
    )
    """P(agent | room), the probabilistic edges to rooms."""


class EdgeDoc(Document):
    source: Symbol
    target: Annotated[StrictStr, Field(max_length=64)]
    kind: Literal["door", "traversable", "in_room", "near_place"]


class GraphFile(Document):
    """A saved P-DSG (``homeemergency-pdsg``): layers in order, then the edges."""

    format: Literal["homeemergency-pdsg"]
    version: StrictInt
    """The format version (this program reads 1)."""
    layers: tuple[Name, ...] = LAYERS
    rooms: list[RoomNodeDoc] = Field(max_length=MAX_NODES)
    places: list[PlaceNodeDoc] = Field(max_length=MAX_NODES)
    objects: list[ObjectNodeDoc] = Field(max_length=MAX_NODES)
    agents: list[AgentNodeDoc] = Field(max_length=MAX_NODES)
    intra_edges: list[EdgeDoc] = Field(max_length=10 * MAX_NODES)
    """Edges within a layer: room–room through a door, place–place."""
    inter_edges: list[EdgeDoc] = Field(max_length=10 * MAX_NODES)
    """Edges between layers: place→room, object→room, object→place."""

    @pydantic.field_validator("version")
    @classmethod
    def _readable_version(cls, value: int) -> int:
        if value < 1:
            raise ValueError(f"expected a positive integer, got {excerpt(value)}")
        if value > GRAPH_VERSION:
            raise ValueError(
                f"version {excerpt(value)} is newer than this program reads ({GRAPH_VERSION})"
            )
        return value

    @pydantic.field_validator("layers")
    @classmethod
    def _layers_in_order(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if tuple(value) != LAYERS:
            raise ValueError(f"expected the layers {', '.join(LAYERS)} in this order")
        return value

    def to_graph(self) -> SceneGraph:
        return SceneGraph(
            rooms=[RoomNode(r.symbol, r.id, r.type, r.centroid, r.free_area) for r in self.rooms],
            places=[PlaceNode(p.symbol, p.position, p.room, p.door) for p in self.places],
            objects=[
                ObjectNode(
                    o.symbol,
                    o.id,
                    o.category,
                    o.room,
                    o.position,
                    o.size,
                    o.height,
                    dict(o.traits),
                    o.source,
                )
                for o in self.objects
            ],
            agents=[AgentNode(a.symbol, a.kind, dict(a.room_probs)) for a in self.agents],
            intra_edges=[Edge(e.source, e.target, e.kind) for e in self.intra_edges],
            inter_edges=[Edge(e.source, e.target, e.kind) for e in self.inter_edges],
        )

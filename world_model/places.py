"""The places layer: a sparse graph of free space the robot can drive through.

Places sit on a lattice of the free space inflated by the robot radius (one place
per lattice block and room, at the block's cell of most clearance), plus *door
places* where the free space of two rooms meets. Edges join places whose straight
segment stays clear, within one room or through a door place, so a path leaves a
room only through a door. Each room has one *viewpoint*: the place that sees most
of the room (ties broken by nearness to the room's free-space centroid).

Queries are cheap (one Dijkstra over a few hundred nodes): paths from the robot to
every room with their first-door bearing (what ``P(a_dir | r)`` needs), and
room-to-room travel costs (what the search order needs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.ndimage as ndi
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from world_model.maps import GridMap

Point = tuple[float, float]
_CHUNK = 2048


@dataclass(frozen=True)
class PlacesSettings:
    """Knobs of the places graph."""

    spacing: float = 0.6  # lattice pitch (m)
    connect_factor: float = 2.9  # edges up to connect_factor × spacing (covers diagonal blocks)
    robot_links: int = 12  # least number of places the robot's position is linked to

    def __post_init__(self) -> None:
        if not 0.1 <= self.spacing <= 3.0:
            raise ValueError(f"spacing: expected 0.1–3.0 m, got {self.spacing}")
        if not 1.0 <= self.connect_factor <= 6.0:
            raise ValueError(f"connect_factor: expected 1.0–6.0, got {self.connect_factor}")
        if not 1 <= self.robot_links <= 200:
            raise ValueError(f"robot_links: expected 1–200, got {self.robot_links}")


@dataclass(frozen=True)
class Place:
    """One node of the places layer (symbol ``p<k>``)."""

    index: int
    x: float
    y: float
    room: str
    door: tuple[str, str] | None = None  # the two rooms a door place joins

    @property
    def symbol(self) -> str:
        return f"p{self.index}"


@dataclass(frozen=True)
class RoomPath:
    """The robot's shortest path through the places graph into one room."""

    room: str
    length: float  # metres, robot position to the room's viewpoint
    waypoints: list[Point]  # robot position first, viewpoint last
    initial_bearing: float | None  # world-frame rad to the first door; None for the own room


def segments_clear(
    grid: GridMap, a: NDArray[np.float64], b: NDArray[np.float64], radius: float
) -> NDArray[np.bool_]:
    """Vectorised :meth:`GridMap.segment_clear` for segments ``a[i] → b[i]`` (shape (n, 2))."""
    if a.shape[0] == 0:
        return np.zeros(0, dtype=np.bool_)
    if a.shape[0] > _CHUNK:
        # Bounded memory: samples per segment × segments can reach millions.
        return np.concatenate(
            [
                segments_clear(grid, a[i : i + _CHUNK], b[i : i + _CHUNK], radius)
                for i in range(0, a.shape[0], _CHUNK)
            ]
        )
    length = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    n = max(2, int(math.ceil(float(length.max()) / (grid.resolution * 0.5))) + 1)
    t = np.linspace(0.0, 1.0, n)[None, :]
    xs = a[:, 0:1] + (b[:, 0:1] - a[:, 0:1]) * t
    ys = a[:, 1:2] + (b[:, 1:2] - a[:, 1:2]) * t
    cols = np.floor((xs - grid.origin[0]) / grid.resolution).astype(np.int64)
    rows = np.floor((ys - grid.origin[1]) / grid.resolution).astype(np.int64)
    inside = (rows >= 0) & (cols >= 0) & (rows < grid.shape[0]) & (cols < grid.shape[1])
    clear = np.zeros(rows.shape, dtype=np.bool_)
    clear[inside] = grid.clearance()[rows[inside], cols[inside]] > radius
    return np.asarray(clear.all(axis=1))


class PlacesGraph:
    """Places, their edges and per-room viewpoints over one :class:`GridMap`."""

    def __init__(
        self,
        grid: GridMap,
        radius: float,
        places: list[Place],
        edges: NDArray[np.int64],
        viewpoints: dict[str, int],
        settings: PlacesSettings,
    ) -> None:
        self.grid = grid
        self.radius = radius
        self.places = places
        self.edges = edges  # (m, 2) undirected, i < j
        self.viewpoints = viewpoints
        self.settings = settings
        self._xy = np.array([[p.x, p.y] for p in places], dtype=np.float64).reshape(-1, 2)
        self._rooms = np.array([grid.room_ids.index(p.room) for p in places], dtype=np.int64)
        self._door_rooms = [
            {grid.room_ids.index(r) for r in p.door} if p.door else set() for p in places
        ]
        d = self._xy[edges[:, 0]] - self._xy[edges[:, 1]] if len(edges) else np.zeros((0, 2))
        self._weights = np.hypot(d[:, 0], d[:, 1])
        n = len(places)
        self._coo_rows = np.concatenate([edges[:, 0], edges[:, 1]])
        self._coo_cols = np.concatenate([edges[:, 1], edges[:, 0]])
        self._coo_w = np.concatenate([self._weights, self._weights])
        self._graph = csr_matrix((self._coo_w, (self._coo_rows, self._coo_cols)), shape=(n, n))

    # --- building -----------------------------------------------------------------

    @classmethod
    def build(
        cls, grid: GridMap, radius: float, settings: PlacesSettings | None = None
    ) -> PlacesGraph:
        """Places on a lattice of the free space for a disc robot of ``radius``."""
        if radius < 0:
            raise ValueError(f"radius: expected ≥ 0 m, got {radius}")
        settings = settings or PlacesSettings()
        free = grid.free_for(radius) & (grid.room_index >= 0)
        clearance = grid.clearance()
        places: list[Place] = []

        # Door places: free cells of one room touching free cells of another.
        boundary = np.zeros(grid.shape, dtype=np.bool_)
        ri = grid.room_index
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            a = (slice(0, grid.shape[0] - dr), slice(max(0, -dc), grid.shape[1] - max(0, dc)))
            b = (slice(dr, grid.shape[0]), slice(max(0, dc), grid.shape[1] + min(0, dc)))
            touch = free[a] & free[b] & (ri[a] != ri[b])
            boundary[a] |= touch
            boundary[b] |= touch
        labels, count = ndi.label(boundary, structure=np.ones((3, 3), dtype=np.int64))
        min_sep = settings.spacing / grid.resolution
        for k in range(1, count + 1):
            cells = np.argwhere(labels == k)
            rooms_here, counts = np.unique(ri[cells[:, 0], cells[:, 1]], return_counts=True)
            if rooms_here.size < 2:
                continue
            pair_idx = rooms_here[np.argsort(-counts)[:2]]
            pair = tuple(sorted(grid.room_ids[int(i)] for i in pair_idx))
            # Wide openings get several door places, one per spacing, most clearance first.
            order = np.argsort(-clearance[cells[:, 0], cells[:, 1]], kind="stable")
            chosen: list[NDArray[np.int64]] = []
            for c in cells[order]:
                if all(float(np.hypot(*(c - o))) >= min_sep for o in chosen):
                    chosen.append(c)
            for c in chosen:
                x, y = grid.to_world((int(c[0]), int(c[1])))
                room = grid.room_ids[int(ri[c[0], c[1]])]
                places.append(Place(len(places), x, y, room, (pair[0], pair[1])))

        # Lattice places: per block and room, the free cell of most clearance.
        k_cells = max(1, int(round(settings.spacing / grid.resolution)))
        rows, cols = np.nonzero(free)
        if rows.size:
            blocks_per_row = grid.shape[1] // k_cells + 1
            block = (rows // k_cells) * blocks_per_row + cols // k_cells
            key = block * (len(grid.room_ids) + 1) + ri[rows, cols]
            order = np.lexsort((-clearance[rows, cols], key))
            first = np.ones(order.size, dtype=np.bool_)
            first[1:] = key[order][1:] != key[order][:-1]
            for i in order[first]:
                x, y = grid.to_world((int(rows[i]), int(cols[i])))
                places.append(Place(len(places), x, y, grid.room_ids[int(ri[rows[i], cols[i]])]))

        edges = _connect(grid, radius, places, settings.spacing * settings.connect_factor)
        # A viewpoint must be reachable: choose among places of the largest connected
        # component (a lattice place wedged behind furniture can be an island).
        viewpoints = _viewpoints(grid, [places[i] for i in _main_component(len(places), edges)])
        return cls(grid, radius, places, edges, viewpoints, settings)

    # --- queries ------------------------------------------------------------------

    def nearest_place(self, x: float, y: float) -> Place:
        """The place nearest (x, y) in a straight line."""
        if not self.places:
            raise ValueError("the places graph is empty: no free space for this robot radius")
        d = np.hypot(self._xy[:, 0] - x, self._xy[:, 1] - y)
        return self.places[int(np.argmin(d))]

    def room_of(self, x: float, y: float) -> str:
        """The room at (x, y), or that of the nearest place when (x, y) is in no room."""
        room = self.grid.room_at(x, y)
        return room if room is not None else self.nearest_place(x, y).room

    def paths_to_rooms(self, x: float, y: float) -> dict[str, RoomPath]:
        """Shortest paths from (x, y) to every reachable room's viewpoint."""
        n = len(self.places)
        if n == 0:
            return {}
        own = self.room_of(x, y)
        dist, pred = self._from_point(x, y)
        out: dict[str, RoomPath] = {}
        for room, vp in self.viewpoints.items():
            if not math.isfinite(dist[vp]):
                continue
            chain: list[int] = []
            node = vp
            while node != n:
                chain.append(node)
                node = int(pred[node])
            chain.reverse()
            waypoints: list[Point] = [(x, y)] + [
                (self.places[i].x, self.places[i].y) for i in chain
            ]
            bearing = None if room == own else self._first_exit_bearing(x, y, own, chain)
            out[room] = RoomPath(room, float(dist[vp]), waypoints, bearing)
        return out

    def travel_cost_matrix(self, room_ids: list[str] | tuple[str, ...]) -> NDArray[np.float64]:
        """Shortest lengths (m) between the rooms' viewpoints; ``inf`` where unreachable."""
        idx = [self.viewpoints.get(r, -1) for r in room_ids]
        out = np.full((len(idx), len(idx)), np.inf)
        known = [i for i, v in enumerate(idx) if v >= 0]
        if not known:
            return out
        d = dijkstra(self._graph, directed=False, indices=[idx[i] for i in known])
        for row, i in enumerate(known):
            for j in known:
                out[i, j] = d[row, idx[j]]
        return out

    def costs_from(
        self, x: float, y: float, room_ids: list[str] | tuple[str, ...]
    ) -> NDArray[np.float64]:
        """Path length (m) from (x, y) to each room's viewpoint, in ``room_ids`` order."""
        dist, _ = self._from_point(x, y)
        return np.array(
            [dist[self.viewpoints[r]] if r in self.viewpoints else np.inf for r in room_ids]
        )

    def distances_from(self, x: float, y: float) -> NDArray[np.float64]:
        """Path length (m) from (x, y) to every place (``inf`` where unreachable)."""
        dist, _ = self._from_point(x, y)
        return dist[: len(self.places)]

    # --- internals ----------------------------------------------------------------

    def _from_point(self, x: float, y: float) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
        """Dijkstra from (x, y), linked to its nearest visible places (node ``n`` is the robot)."""
        n = len(self.places)
        d = np.hypot(self._xy[:, 0] - x, self._xy[:, 1] - y)
        # Every place within edge reach (as a place there would be linked), at least k nearest.
        order = np.argsort(d)
        reach = self.settings.spacing * self.settings.connect_factor
        near = order[: max(self.settings.robot_links, int(np.count_nonzero(d <= reach)))]
        start = np.repeat(np.array([[x, y]], dtype=np.float64), near.size, axis=0)
        ok = segments_clear(self.grid, start, self._xy[near], self.radius)
        if not ok.any():
            # Wedged against an obstacle: the robot's own footprint is not clear, so
            # fall back to sight lines alone, then to the nearest place.
            ok = segments_clear(self.grid, start, self._xy[near], 0.0)
            if not ok.any():
                ok[0] = True
        links = near[ok]
        rows = np.concatenate([self._coo_rows, np.full(links.size, n), links])
        cols = np.concatenate([self._coo_cols, links, np.full(links.size, n)])
        w = np.concatenate([self._coo_w, d[links], d[links]])
        g = csr_matrix((w, (rows, cols)), shape=(n + 1, n + 1))
        dist, pred = dijkstra(g, directed=True, indices=n, return_predecessors=True)
        return dist, pred

    def _first_exit_bearing(self, x: float, y: float, own: str, chain: list[int]) -> float | None:
        own_i = self.grid.room_ids.index(own)
        for i in chain:
            p = self.places[i]
            if (p.door is not None and own_i in self._door_rooms[i]) or p.room != own:
                return math.atan2(p.y - y, p.x - x)
        return None


def _connect(grid: GridMap, radius: float, places: list[Place], reach: float) -> NDArray[np.int64]:
    """Edges between places within ``reach`` whose segment is clear, room rules applied."""
    n = len(places)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    xy = np.array([[p.x, p.y] for p in places])
    ii, jj = np.triu_indices(n, k=1)
    d = np.hypot(xy[ii, 0] - xy[jj, 0], xy[ii, 1] - xy[jj, 1])
    near = d <= reach
    ii, jj = ii[near], jj[near]
    rooms_of = [{p.room} | set(p.door or ()) for p in places]
    allowed = np.array(
        [
            (places[i].room == places[j].room and places[i].door is None and places[j].door is None)
            or (
                places[i].door is not None
                and places[j].room in rooms_of[i]
                and places[j].door is None
            )
            or (
                places[j].door is not None
                and places[i].room in rooms_of[j]
                and places[i].door is None
            )
            or (
                places[i].door is not None
                and places[j].door is not None
                and bool(rooms_of[i] & rooms_of[j])
            )
            for i, j in zip(ii.tolist(), jj.tolist(), strict=True)
        ],
        dtype=np.bool_,
    ).reshape(-1)
    ii, jj = ii[allowed], jj[allowed]
    ok = segments_clear(grid, xy[ii], xy[jj], radius)
    return np.stack([ii[ok], jj[ok]], axis=1).astype(np.int64)


def _main_component(n: int, edges: NDArray[np.int64]) -> list[int]:
    if n == 0:
        return []
    if len(edges) == 0:
        return list(range(n))
    adj = csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, labels = connected_components(adj, directed=False)
    main = int(np.argmax(np.bincount(labels)))
    return [i for i in range(n) if labels[i] == main]


def _viewpoints(grid: GridMap, places: list[Place]) -> dict[str, int]:
    """Per room, the non-door place that sees most of the room's places."""
    out: dict[str, int] = {}
    for room in grid.room_ids:
        members = [p for p in places if p.room == room and p.door is None]
        if not members:
            members = [p for p in places if p.room == room]
        if not members:
            continue
        xy = np.array([[p.x, p.y] for p in members])
        m = len(members)
        # Sight is symmetric: test each pair once and count it for both ends.
        ii, jj = np.triu_indices(m, k=1)
        vis = segments_clear(grid, xy[ii], xy[jj], 0.0).astype(np.float64)
        seen = np.bincount(ii, vis, minlength=m) + np.bincount(jj, vis, minlength=m)
        centroid = xy.mean(axis=0)
        off = np.hypot(xy[:, 0] - centroid[0], xy[:, 1] - centroid[1])
        best = max(range(m), key=lambda k: (int(seen[k]), -float(off[k])))
        out[room] = members[best].index
    return out

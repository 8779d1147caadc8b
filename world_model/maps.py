"""The 2-D maps a robot is given: occupancy and rooms on one grid.

Cells are indexed ``[row, col]`` with row 0 at the bottom (``y = origin_y``), so
``x = origin_x + (col + 0.5) * resolution`` and likewise for y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.ndimage as ndi
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from interfaces import grid as wire
from interfaces.messages import BackendInfo, SchemaError

Cell = tuple[int, int]

_NEIGHBOURS = ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2.0)), (1, -1, math.sqrt(2.0)))


@dataclass
class GridMap:
    """Occupancy (True = blocked) and room index (-1 = no room) on one grid."""

    origin: tuple[float, float]
    resolution: float
    occupied: NDArray[np.bool_]
    room_index: NDArray[np.int16]
    room_ids: tuple[str, ...]
    _clearance: NDArray[np.float32] | None = field(default=None, repr=False)
    _graphs: dict[float, tuple[csr_matrix, NDArray[np.int64]]] = field(
        default_factory=dict, repr=False
    )

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))

    def to_cell(self, x: float, y: float) -> Cell:
        col = int(math.floor((x - self.origin[0]) / self.resolution))
        row = int(math.floor((y - self.origin[1]) / self.resolution))
        return (row, col)

    def to_world(self, cell: Cell) -> tuple[float, float]:
        row, col = cell
        return (
            self.origin[0] + (col + 0.5) * self.resolution,
            self.origin[1] + (row + 0.5) * self.resolution,
        )

    def in_bounds(self, cell: Cell) -> bool:
        return 0 <= cell[0] < self.shape[0] and 0 <= cell[1] < self.shape[1]

    def clearance(self) -> NDArray[np.float32]:
        """Distance in metres from each cell centre to the nearest blocked cell."""
        if self._clearance is None:
            self._clearance = (
                ndi.distance_transform_edt(~self.occupied).astype(np.float32) * self.resolution
            )
        return self._clearance

    def free_for(self, radius: float) -> NDArray[np.bool_]:
        """Cells where a disc robot of ``radius`` fits."""
        return self.clearance() > radius

    def is_free(self, x: float, y: float, radius: float = 0.0) -> bool:
        cell = self.to_cell(x, y)
        if not self.in_bounds(cell):
            return False
        return bool(self.clearance()[cell] > radius)

    def room_at(self, x: float, y: float) -> str | None:
        cell = self.to_cell(x, y)
        if not self.in_bounds(cell):
            return None
        idx = int(self.room_index[cell])
        return self.room_ids[idx] if idx >= 0 else None

    def segment_clear(
        self, a: tuple[float, float], b: tuple[float, float], radius: float = 0.0
    ) -> bool:
        """Whether the straight segment a→b stays in cells with clearance > radius."""
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        n = max(2, int(math.ceil(length / (self.resolution * 0.5))) + 1)
        if n <= 24:
            # A robot's step: the same samples without numpy's per-call overhead.
            clear = self.clearance()
            rows_n, cols_n = self.shape
            sx, sy = (b[0] - a[0]) / (n - 1), (b[1] - a[1]) / (n - 1)
            for i in range(n):
                x = a[0] + i * sx if i < n - 1 else b[0]
                y = a[1] + i * sy if i < n - 1 else b[1]
                c = math.floor((x - self.origin[0]) / self.resolution)
                r = math.floor((y - self.origin[1]) / self.resolution)
                if r < 0 or c < 0 or r >= rows_n or c >= cols_n or not clear[r, c] > radius:
                    return False
            return True
        xs = np.linspace(a[0], b[0], n)
        ys = np.linspace(a[1], b[1], n)
        cols = np.floor((xs - self.origin[0]) / self.resolution).astype(np.int64)
        rows = np.floor((ys - self.origin[1]) / self.resolution).astype(np.int64)
        if (
            rows.min() < 0
            or cols.min() < 0
            or rows.max() >= self.shape[0]
            or cols.max() >= self.shape[1]
        ):
            return False
        return bool(np.all(self.clearance()[rows, cols] > radius))

    # --- geodesic distances ------------------------------------------------------

    def _graph(self, radius: float) -> tuple[csr_matrix, NDArray[np.int64]]:
        """8-connected graph over cells free for ``radius``; cached per radius."""
        key = round(radius, 4)
        if key in self._graphs:
            return self._graphs[key]
        free = self.free_for(radius)
        rows_n, cols_n = self.shape
        index = np.full(self.shape, -1, dtype=np.int64)
        index[free] = np.arange(int(free.sum()))
        src: list[NDArray[np.int64]] = []
        dst: list[NDArray[np.int64]] = []
        wts: list[NDArray[np.float64]] = []
        for dr, dc, step in _NEIGHBOURS:
            r0, r1 = max(0, -dr), rows_n - max(0, dr)
            c0, c1 = max(0, -dc), cols_n - max(0, dc)
            a = index[r0:r1, c0:c1]
            b = index[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            ok = (a >= 0) & (b >= 0)
            src.append(a[ok])
            dst.append(b[ok])
            wts.append(np.full(int(ok.sum()), step * self.resolution))
        s, d, w = np.concatenate(src), np.concatenate(dst), np.concatenate(wts)
        n = int(free.sum())
        graph = csr_matrix(
            (np.concatenate([w, w]), (np.concatenate([s, d]), np.concatenate([d, s]))), shape=(n, n)
        )
        self._graphs[key] = (graph, index)
        return graph, index

    def nearest_free(self, x: float, y: float, radius: float) -> Cell | None:
        """The free cell (for ``radius``) closest to (x, y), or None if none exists."""
        free = self.free_for(radius)
        cell = self.to_cell(x, y)
        if self.in_bounds(cell) and free[cell]:
            return cell
        rows, cols = np.nonzero(free)
        if rows.size == 0:
            return None
        d2 = (rows - cell[0]) ** 2 + (cols - cell[1]) ** 2
        k = int(np.argmin(d2))
        return (int(rows[k]), int(cols[k]))

    def distance_field(
        self, x: float, y: float, radius: float
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Geodesic distance (m) from (x, y) to every cell, and predecessors.

        Unreachable or blocked cells get ``inf``. Predecessors are in the flat
        index of free cells; use :meth:`path_from_field` to walk them.
        """
        graph, index = self._graph(radius)
        start = self.nearest_free(x, y, radius)
        dist = np.full(self.shape, np.inf)
        if start is None:
            return dist, np.full(0, -9999, dtype=np.int64)
        d, pred = dijkstra(
            graph, directed=False, indices=int(index[start]), return_predecessors=True
        )
        dist[index >= 0] = d
        return dist, pred

    def path_from_field(
        self, pred: NDArray[np.int64], radius: float, goal: Cell
    ) -> list[tuple[float, float]]:
        """Walk predecessors back from ``goal`` to the field's source (in world coordinates)."""
        _, index = self._graph(radius)
        cells = np.argwhere(index >= 0)
        node = int(index[goal]) if self.in_bounds(goal) else -1
        if node < 0:
            return []
        out = []
        while node >= 0:
            out.append(self.to_world((int(cells[node][0]), int(cells[node][1]))))
            node = int(pred[node])
        out.reverse()
        return out

    def room_mask(self, room_id: str) -> NDArray[np.bool_]:
        mask: NDArray[np.bool_] = self.room_index == self.room_ids.index(room_id)
        return mask


def grid_from_info(info: BackendInfo) -> GridMap:
    """The occupancy and room maps a backend hands the robot."""
    try:
        a = wire.decode_grid(
            info.map_origin,
            info.map_resolution,
            info.map_shape,
            info.occupancy_b64,
            info.room_index_b64,
            info.room_ids,
        )
    except wire.GridEncodingError as exc:
        raise SchemaError(f"backend_info/1: {exc}") from exc
    return GridMap(a.origin, a.resolution, a.occupied, a.room_index, a.room_ids)


def encode_grid(grid: GridMap) -> dict[str, object]:
    """The ``map_*`` fields of a backend's info message for ``grid``."""
    return wire.encode_grid(
        grid.origin, grid.resolution, grid.occupied, grid.room_index, grid.room_ids
    )

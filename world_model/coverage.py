"""How much of a room a 360° look from one spot really saw.

A scan from the doorway of an L-shaped living room sees half of it; a scan in
the middle of a bathroom sees all of it. The ``coverage`` inference option
lowers a checked room by ``p_detect × coverage`` instead of a fixed factor, and
this module measures the coverage on the occupancy map: rays from the robot in
every direction, stopped by the first blocked cell (walls and furniture) or at
the verifier's range, and the share of the room's free cells they reach.

The occupancy map is 2-D, so what blocks the view comes from the scene graph:
walls and tall furniture (shelves, wardrobes, fridges) do, furniture the camera
sees over (tables, beds, sofas: lower than ``see_over_m``) does not. The floor
right behind a low object still counts as seen, which is the measure's error.
"""

from __future__ import annotations

import math
import zlib
from collections import OrderedDict
from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from world_model.maps import GridMap
from world_model.pdsg import ObjectNode


def footprint(grid: GridMap, o: ObjectNode) -> tuple[slice, slice]:
    """The object's cells (rows, columns): its bounding box, one cell wider all round for
    the rasteriser's rounding."""
    res = grid.resolution
    hx, hy = o.size[0] / 2 + res, o.size[1] / 2 + res
    r0, c0 = grid.to_cell(o.position[0] - hx, o.position[1] - hy)
    r1, c1 = grid.to_cell(o.position[0] + hx, o.position[1] + hy)
    return slice(max(r0, 0), r1 + 1), slice(max(c0, 0), c1 + 1)


def view_blockers(
    grid: GridMap, objects: Iterable[ObjectNode] = (), see_over_m: float = 1.0
) -> NDArray[np.bool_]:
    """Blocked cells that also block the view: all but low objects' footprints."""
    blocked = grid.occupied.copy()
    for o in objects:
        if o.height < see_over_m:
            blocked[footprint(grid, o)] = False
    # Walls stay: a cell blocked in the map but in no room is structure.
    blocked |= grid.occupied & (grid.room_index < 0)
    return blocked


def seen_cells(
    grid: GridMap,
    xy: tuple[float, float],
    max_range_m: float = 5.0,
    n_rays: int = 720,
    blockers: NDArray[np.bool_] | None = None,
) -> NDArray[np.bool_]:
    """Cells a full turn at ``xy`` has in line of sight within ``max_range_m``.

    ``blockers``: what stops a ray (default every blocked cell of the map).
    """
    if max_range_m <= 0:
        raise ValueError(f"max_range_m: expected > 0, got {max_range_m}")
    if n_rays < 8:
        raise ValueError(f"n_rays: expected at least 8, got {n_rays}")
    angles = np.linspace(0.0, 2.0 * math.pi, n_rays, endpoint=False)
    return _cast(grid, xy, angles, max_range_m, blockers)


# Full turns from fixed places (the places graph's nodes) against one map, kept in a
# worker across episodes of the same home: a search asks the same spots again and again.
# Packed to bits: a home's map is ~10^5 cells, so an entry is ~10 KB.
_SEEN_FROM: OrderedDict[tuple[object, ...], NDArray[np.uint8]] = OrderedDict()
_SEEN_FROM_MAX = 4096


def seen_from(
    grid: GridMap,
    spots: Sequence[tuple[float, float]],
    max_range_m: float,
    blockers: NDArray[np.bool_],
) -> list[NDArray[np.bool_]]:
    """:func:`seen_cells` (default rays) from each spot as a flat mask, remembered per
    map and spot."""
    view_map = (
        grid.shape,
        grid.origin,
        grid.resolution,
        zlib.crc32(np.packbits(blockers).tobytes()),
        max_range_m,
    )
    rows, cols = grid.shape
    masks = []
    for xy in spots:
        key = (*view_map, xy)
        hit = _SEEN_FROM.get(key)
        if hit is None:
            hit = np.packbits(seen_cells(grid, xy, max_range_m, blockers=blockers).ravel())
            _SEEN_FROM[key] = hit
            if len(_SEEN_FROM) > _SEEN_FROM_MAX:
                _SEEN_FROM.popitem(last=False)
        else:
            _SEEN_FROM.move_to_end(key)
        masks.append(np.unpackbits(hit, count=rows * cols).view(np.bool_))
    return masks


def seen_in_view(
    grid: GridMap,
    xy: tuple[float, float],
    yaw: float,
    hfov_deg: float = 90.0,
    max_range_m: float = 5.0,
    blockers: NDArray[np.bool_] | None = None,
) -> NDArray[np.bool_]:
    """Cells one camera view (heading ``yaw``, field of view ``hfov_deg``) has in sight."""
    if max_range_m <= 0:
        raise ValueError(f"max_range_m: expected > 0, got {max_range_m}")
    if not 0.0 < hfov_deg <= 360.0:
        raise ValueError(f"hfov_deg: expected 0–360, got {hfov_deg}")
    half = math.radians(hfov_deg) / 2.0
    # The 360° turn's ray density (720 rays), over the field of view.
    angles = yaw + np.linspace(-half, half, max(8, round(720 * hfov_deg / 360.0)))
    # The surface a ray stops at (a cooker, a bed's side) is in view too.
    return _cast(grid, xy, angles, max_range_m, blockers, surfaces=True)


def _cast(
    grid: GridMap,
    xy: tuple[float, float],
    angles: NDArray[np.float64],
    max_range_m: float,
    blockers: NDArray[np.bool_] | None,
    surfaces: bool = False,
) -> NDArray[np.bool_]:
    res = grid.resolution
    # Half-cell steps so a ray cannot skip a blocked cell diagonally.
    r = np.arange(0.5 * res, max_range_m + 1e-9, 0.5 * res)
    xs = xy[0] + np.cos(angles)[:, None] * r
    ys = xy[1] + np.sin(angles)[:, None] * r
    cols = np.floor((xs - grid.origin[0]) / res).astype(np.int64)
    rows = np.floor((ys - grid.origin[1]) / res).astype(np.int64)
    rows_n, cols_n = grid.shape
    inside = (rows >= 0) & (cols >= 0) & (rows < rows_n) & (cols < cols_n)
    blocked = np.ones(rows.shape, dtype=bool)  # off the map blocks like a wall
    stop = grid.occupied if blockers is None else blockers
    blocked[inside] = stop[rows[inside], cols[inside]]
    # Everything beyond a ray's first blocked sample is hidden.
    hits = np.cumsum(blocked, axis=1)
    visible = hits == 0
    if surfaces:
        visible |= (hits == 1) & blocked & inside
    seen = np.zeros(grid.shape, dtype=bool)
    seen[rows[visible], cols[visible]] = True
    return seen


def room_floor(grid: GridMap, room: str) -> NDArray[np.bool_]:
    """The room's free cells: the floor a scan can see."""
    if room not in grid.room_ids:
        raise ValueError(f"room: unknown room {room!r}")
    floor: NDArray[np.bool_] = grid.room_mask(room) & ~grid.occupied
    return floor


def room_coverage(
    grid: GridMap,
    room: str,
    xy: tuple[float, float],
    max_range_m: float = 5.0,
    n_rays: int = 720,
    blockers: NDArray[np.bool_] | None = None,
) -> float:
    """Fraction (0–1) of ``room``'s free floor a full turn at ``xy`` has in view."""
    floor = room_floor(grid, room)
    total = int(np.count_nonzero(floor))
    if total == 0:
        return 0.0
    seen = seen_cells(grid, xy, max_range_m, n_rays, blockers)
    return float(np.count_nonzero(seen & floor)) / total

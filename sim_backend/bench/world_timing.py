"""Timings of the world model's hot paths: ``python -m sim_backend.bench.world_timing``.

Prints medians over repeats (never asserted in tests):
- the paper's step-likelihood posterior update for 12 rooms (target < 1 ms);
- paths and first-door bearings from the robot to every room of a 12-room home,
  plus the room-to-room travel costs (target < 5 ms);
- the expected-time search order by exact DP for 12 rooms (target < 50 ms).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from sim_backend.raster import rasterize
from sim_backend.scene import Door, Room, Scene
from world_model.coverage import room_coverage, view_blockers
from world_model.inference_options import preset
from world_model.places import PlacesGraph
from world_model.search_order import expected_time, expected_time_order, greedy_order


def grid_home(cols: int = 4, rows: int = 3, w: float = 4.0, h: float = 3.5) -> Scene:
    """``cols × rows`` rectangular rooms; doors join each row and the rows' first rooms
    and every other column, so some rooms are several doors away."""
    rooms = []
    for r in range(rows):
        for c in range(cols):
            x0, y0 = c * w, r * h
            poly = ((x0, y0), (x0 + w, y0), (x0 + w, y0 + h), (x0, y0 + h))
            rooms.append(Room(f"room_{r}_{c}", "other", (poly,)))
    doors = []
    for r in range(rows):
        for c in range(cols - 1):
            x, y = (c + 1) * w, r * h + h / 2
            doors.append(
                Door(
                    f"d_{r}_{c}_h",
                    (f"room_{r}_{c}", f"room_{r}_{c + 1}"),
                    ((x, y - 0.45), (x, y + 0.45)),
                )
            )
    for r in range(rows - 1):
        for c in range(0, cols, 2):
            x, y = c * w + w / 2, (r + 1) * h
            doors.append(
                Door(
                    f"d_{r}_{c}_v",
                    (f"room_{r}_{c}", f"room_{r + 1}_{c}"),
                    ((x - 0.45, y), (x + 0.45, y)),
                )
            )
    return Scene("bench_grid_home", tuple(rooms), tuple(doors), ())


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm caches
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(samples)


def main(repeats: int = 200, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    scene = grid_home()
    grid = rasterize(scene, 0.05)
    room_ids = list(grid.room_ids)
    n = len(room_ids)

    t0 = time.perf_counter()
    places = PlacesGraph.build(grid, 0.2)
    build_ms = (time.perf_counter() - t0) * 1e3
    robot = (1.0, 1.0)

    options = preset("paper")
    prior = rng.dirichlet(np.ones(n))
    label = rng.dirichlet(np.ones(n))
    paths = places.paths_to_rooms(*robot)
    bearings = np.array(
        [
            math.nan if paths[r].initial_bearing is None else paths[r].initial_bearing
            for r in room_ids
        ],
        dtype=np.float64,
    )
    update_ms = median_ms(lambda: options.update(prior, label, bearings, 0.3), repeats * 10)
    paths_ms = median_ms(lambda: places.paths_to_rooms(*robot), repeats)
    both_ms = median_ms(
        lambda: (places.paths_to_rooms(*robot), places.travel_cost_matrix(room_ids)), repeats
    )

    c0 = places.costs_from(*robot, room_ids)
    cb = places.travel_cost_matrix(room_ids)
    probs = rng.dirichlet(np.ones(n))
    dp_ms = median_ms(lambda: expected_time_order(probs, c0, cb, 6.0), max(10, repeats // 10))
    order = expected_time_order(probs, c0, cb, 6.0)
    gain = expected_time(greedy_order(probs), probs, c0, cb, 6.0) / expected_time(
        order, probs, c0, cb, 6.0
    )

    blockers = view_blockers(grid)
    cover_ms = median_ms(
        lambda: room_coverage(grid, room_ids[0], robot, 5.0, blockers=blockers), repeats
    )

    print(
        f"home: {n} rooms, {grid.shape[1]}×{grid.shape[0]} cells at {grid.resolution} m; "
        f"{len(places.places)} places, {len(places.edges)} edges (build {build_ms:.0f} ms, once)"
    )
    print(f"step-likelihood posterior update, {n} rooms:    {update_ms:8.3f} ms  (target < 1)")
    print(f"paths + bearings robot → every room:           {paths_ms:8.3f} ms")
    print(f"  … plus room-to-room travel cost matrix:      {both_ms:8.3f} ms  (target < 5)")
    print(f"expected-time search order, exact DP, {n} rooms: {dp_ms:8.3f} ms  (target < 50)")
    print(f"  greedy / optimal expected time on this draw: {gain:8.2f}×")
    print(f"coverage of one scan (720 rays, 5 m):          {cover_ms:8.3f} ms")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=200, help="timing repeats (median reported)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    main(args.repeats, args.seed)

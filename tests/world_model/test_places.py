"""The places graph on the example home: reachability, lengths, first-door bearings."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim_backend.raster import rasterize
from sim_backend.scene import OUTSIDE, Scene, load_scene
from world_model.maps import GridMap
from world_model.places import PlacesGraph, PlacesSettings

HOME = Path(__file__).resolve().parents[2] / "sim_backend" / "homes" / "example_home.json"
RADIUS = 0.2
STARTS = [(5.2, 2.0), (2.0, 1.9), (9.05, 7.2), (1.0, 8.0), (9.4, 2.5), (11.5, 2.0)]


@pytest.fixture(scope="module")
def scene() -> Scene:
    return load_scene(HOME)


@pytest.fixture(scope="module")
def grid(scene: Scene) -> GridMap:
    return rasterize(scene, 0.05)


@pytest.fixture(scope="module")
def graph(grid: GridMap) -> PlacesGraph:
    return PlacesGraph.build(grid, RADIUS)


def bearing(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])


def wrapped(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def test_places_are_free_in_rooms_and_doors_are_found(
    scene: Scene, grid: GridMap, graph: PlacesGraph
) -> None:
    assert len({p.symbol for p in graph.places}) == len(graph.places)
    for p in graph.places:
        assert grid.is_free(p.x, p.y, RADIUS)
        assert grid.room_at(p.x, p.y) == p.room
    for door in scene.doors:
        if OUTSIDE in door.rooms:
            continue
        mx, my = door.midpoint
        near = [
            p
            for p in graph.places
            if p.door == tuple(sorted(door.rooms)) and math.hypot(p.x - mx, p.y - my) < 0.5
        ]
        assert near, f"no door place for {door.id}"


@pytest.mark.parametrize("start", STARTS)
def test_every_room_reachable_and_lengths_match_geodesic(
    grid: GridMap, graph: PlacesGraph, start: tuple[float, float]
) -> None:
    assert grid.is_free(*start, RADIUS)
    paths = graph.paths_to_rooms(*start)
    assert set(paths) == set(grid.room_ids)
    dist, _ = grid.distance_field(*start, RADIUS)
    for room, path in paths.items():
        assert path.waypoints[0] == start
        end = path.waypoints[-1]
        assert grid.room_at(*end) == room
        steps = np.diff(np.array(path.waypoints), axis=0)
        assert path.length == pytest.approx(float(np.hypot(steps[:, 0], steps[:, 1]).sum()))
        assert path.length >= math.hypot(end[0] - start[0], end[1] - start[1]) - 1e-9
        geodesic = float(dist[grid.to_cell(*end)])
        assert abs(path.length - geodesic) <= 0.15 * geodesic + 0.1, room
        for a, b in zip(path.waypoints[1:], path.waypoints[2:], strict=False):
            assert grid.segment_clear(a, b, RADIUS)


def test_initial_bearing_points_at_the_first_door(scene: Scene, graph: PlacesGraph) -> None:
    def door(a: str, b: str) -> tuple[float, float]:
        return next(d.midpoint for d in scene.doors if set(d.rooms) == {a, b})

    start = (5.2, 2.0)  # hallway, south end
    paths = graph.paths_to_rooms(*start)
    assert paths["hallway"].initial_bearing is None
    for room in ("living_room", "office", "bedroom_2", "bedroom", "bathroom"):
        got = paths[room].initial_bearing
        assert got is not None
        assert wrapped(got, bearing(start, door(room, "hallway"))) < math.radians(15), room

    start = (2.0, 1.9)  # living room
    paths = graph.paths_to_rooms(*start)
    assert paths["living_room"].initial_bearing is None
    to_kitchen = paths["kitchen"].initial_bearing
    assert to_kitchen is not None
    assert wrapped(to_kitchen, bearing(start, door("living_room", "kitchen"))) < math.radians(15)
    for room in ("hallway", "office", "bedroom"):
        got = paths[room].initial_bearing
        assert got is not None
        assert wrapped(got, bearing(start, door("living_room", "hallway"))) < math.radians(15)


def test_travel_cost_matrix(grid: GridMap, graph: PlacesGraph) -> None:
    rooms = list(grid.room_ids)
    m = graph.travel_cost_matrix(rooms)
    assert m.shape == (len(rooms), len(rooms))
    assert np.all(np.isfinite(m))
    assert np.allclose(np.diag(m), 0.0)
    assert np.allclose(m, m.T)
    # Shortest paths: no detour through a third room is shorter.
    assert np.all(m[:, None, :] <= m[:, :, None] + m[None, :, :] + 1e-9)
    # Neighbours through one door are closer than rooms across the home.
    i = rooms.index
    assert m[i("bedroom_2"), i("bathroom")] < m[i("bedroom_2"), i("kitchen")]
    costs = graph.costs_from(5.2, 2.0, rooms)
    paths = graph.paths_to_rooms(5.2, 2.0)
    assert costs == pytest.approx([paths[r].length for r in rooms])


def test_nearest_place_and_outside_start(graph: PlacesGraph) -> None:
    p = graph.nearest_place(2.0, 2.0)
    assert p.room == "living_room"
    assert math.hypot(p.x - 2.0, p.y - 2.0) < 0.6
    # A start wedged in furniture, or just off the map, still gets paths.
    for start in ((9.0, 7.5), (-0.2, 2.0)):
        paths = graph.paths_to_rooms(*start)
        assert set(paths) == set(graph.grid.room_ids)


def test_settings_validate() -> None:
    with pytest.raises(ValueError, match="spacing"):
        PlacesSettings(spacing=0.0)


def test_twelve_room_home_bearings_point_at_own_room_doors() -> None:
    from sim_backend.bench.world_timing import grid_home

    home = grid_home()
    grid = rasterize(home, 0.05)
    graph = PlacesGraph.build(grid, RADIUS)
    start = (1.0, 1.0)
    own = grid.room_at(*start)
    paths = graph.paths_to_rooms(*start)
    assert len(paths) == 12
    exits = [d.midpoint for d in home.doors if own in d.rooms]
    for room, path in paths.items():
        if room == own:
            assert path.initial_bearing is None
            continue
        got = path.initial_bearing
        assert got is not None
        assert min(wrapped(got, bearing(start, e)) for e in exits) < math.radians(15), room
    costs = graph.travel_cost_matrix(grid.room_ids)
    assert np.all(np.isfinite(costs))

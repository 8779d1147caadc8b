"""Scan coverage on the occupancy map, and the ``coverage`` option that uses it."""

from __future__ import annotations

import numpy as np
import pytest

from robot_app.launch import default_traits, scene_objects
from sim_backend.raster import rasterize
from sim_backend.scene import Scene
from world_model.coverage import room_coverage, seen_cells, seen_from, view_blockers
from world_model.inference import SourceInference
from world_model.inference_options import preset
from world_model.maps import GridMap
from world_model.pdsg import SceneGraph
from world_model.places import PlacesGraph

RES = 0.05


def box_room(width_m: float, depth_m: float) -> GridMap:
    """One room with walls all round; cell (0, 0) at the origin."""
    rows, cols = round(depth_m / RES) + 2, round(width_m / RES) + 2
    occupied = np.zeros((rows, cols), dtype=bool)
    occupied[0, :] = occupied[-1, :] = occupied[:, 0] = occupied[:, -1] = True
    room_index = np.zeros((rows, cols), dtype=np.int16)
    return GridMap((0.0, 0.0), RES, occupied, room_index, ("room",))


def test_a_turn_in_the_middle_of_an_empty_room_sees_all_of_it() -> None:
    grid = box_room(4.0, 4.0)
    assert room_coverage(grid, "room", (2.0, 2.0)) > 0.97


def test_a_partition_hides_the_far_half() -> None:
    grid = box_room(4.0, 4.0)
    grid.occupied[1:-1, 40] = True  # a wall at x = 2.0 m, no opening
    got = room_coverage(grid, "room", (1.0, 2.0))
    assert 0.45 < got < 0.52


def test_the_view_range_limits_a_long_room() -> None:
    grid = box_room(12.0, 2.0)
    got = room_coverage(grid, "room", (6.0, 1.0), max_range_m=3.0)
    assert 0.45 < got < 0.55
    assert room_coverage(grid, "room", (6.0, 1.0), max_range_m=7.0) > 0.97


def test_remembered_turns_follow_the_blockers() -> None:
    """The remembered turn from a spot is the same turn, and a map whose blockers
    changed (a partition put up) is not answered from memory."""
    grid = box_room(4.0, 4.0)
    open_room = grid.occupied.copy()
    before = seen_from(grid, [(1.0, 2.0)], 5.0, open_room)[0]
    assert np.array_equal(before, seen_cells(grid, (1.0, 2.0), 5.0, blockers=open_room).ravel())
    walled = open_room.copy()
    walled[1:-1, 40] = True
    after = seen_from(grid, [(1.0, 2.0)], 5.0, walled)[0]
    assert np.count_nonzero(after) < 0.6 * np.count_nonzero(before)
    assert np.array_equal(seen_from(grid, [(1.0, 2.0)], 5.0, open_room)[0], before)


def test_bad_arguments_are_named() -> None:
    grid = box_room(2.0, 2.0)
    with pytest.raises(ValueError, match="unknown room 'attic'"):
        room_coverage(grid, "attic", (1.0, 1.0))
    with pytest.raises(ValueError, match="max_range_m"):
        room_coverage(grid, "room", (1.0, 1.0), max_range_m=0.0)


EngineParts = tuple[GridMap, SceneGraph, PlacesGraph]


@pytest.fixture(scope="module")
def engine_parts(example_scene: Scene) -> EngineParts:
    grid = rasterize(example_scene, RES)
    places = PlacesGraph.build(grid, 0.25)
    objects = scene_objects(example_scene, default_traits())
    graph = SceneGraph.build(grid, places, {r.id: r.type for r in example_scene.rooms}, objects, {})
    return grid, graph, places


def test_a_scan_from_the_doorway_lowers_a_room_less_than_one_from_inside(
    engine_parts: EngineParts,
) -> None:
    grid, graph, places = engine_parts

    def free_spot_in(room: str) -> tuple[float, float]:
        rows, cols = np.nonzero(grid.room_mask(room))
        mid = grid.to_world((int(np.median(rows)), int(np.median(cols))))
        cell = grid.nearest_free(*mid, 0.25)
        assert cell is not None
        return grid.to_world(cell)

    centre = free_spot_in("kitchen")
    # A spot in the hallway: the kitchen is at most glimpsed through its door.
    outside = free_spot_in("hallway")
    blockers = view_blockers(grid, graph.objects)
    inside_cov = room_coverage(grid, "kitchen", centre, blockers=blockers)
    outside_cov = room_coverage(grid, "kitchen", outside, blockers=blockers)
    assert inside_cov > 0.6 and outside_cov < inside_cov

    def p_kitchen(seen_from: tuple[float, float]) -> float:
        inf = SourceInference(graph, places, preset("coverage"))
        inf.room_checked("kitchen", 1.0, seen_from)
        return float(inf.prior[inf.room_ids.index("kitchen")])

    n = len(graph.room_ids)
    for cov, where in ((inside_cov, centre), (outside_cov, outside)):
        # Bayes by hand: the kitchen's mass times (1 - p_detect * coverage), renormalised.
        keep = (1.0 / n) * (1.0 - 0.9 * cov)
        assert p_kitchen(where) == pytest.approx(keep / (keep + (n - 1) / n), rel=1e-9)
    assert p_kitchen(outside) > p_kitchen(centre)
    # Paper mode ignores where the scan was made.
    paper = SourceInference(graph, places, preset("paper"))
    paper.room_checked("kitchen", 1.0, outside)
    assert paper.prior[paper.room_ids.index("kitchen")] == pytest.approx(0.1 / (0.1 + n - 1))


def test_a_glimpse_leaves_the_room_open_with_a_better_spot_to_look_from(
    engine_parts: EngineParts,
) -> None:
    grid, graph, places = engine_parts
    hall = grid.room_mask("hallway")
    rows, cols = np.nonzero(hall)
    cell = grid.nearest_free(*grid.to_world((int(np.median(rows)), int(np.median(cols)))), 0.25)
    assert cell is not None
    outside = grid.to_world(cell)
    inf = SourceInference(graph, places, preset("coverage"))
    inf.room_checked("kitchen", 1.0, outside)
    k = inf.room_ids.index("kitchen")
    assert not inf.checked[k], "a glance from the hallway must not clear the kitchen"
    spot = inf.target_of("kitchen", outside)
    assert spot is not None and grid.room_at(*spot) == "kitchen"
    # The second scan, from the chosen spot, sees the rest and closes the room.
    inf.room_checked("kitchen", 1.0, spot)
    assert inf.checked[k]
    assert inf.prior[k] < 0.1 / (0.1 + len(inf.room_ids) - 1) * 1.5
    # The paper's update closes it at once, wherever the scan was made.
    paper = SourceInference(graph, places, preset("paper"))
    paper.room_checked("kitchen", 1.0, outside)
    assert paper.checked[k]

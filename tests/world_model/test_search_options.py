"""Search that spends steps where the emergency is likely: the named search options.

Partial scans skip headings already seen, glimpses count as coverage, the room
order counts the step cost of scans, a repeated sound re-infers from where the
robot heard it, and a fire is looked for near the objects that cause fires.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from interfaces.messages import EmergencyClass
from robot_app.launch import default_traits, scene_objects
from sim_backend.raster import rasterize
from sim_backend.scene import Scene
from world_model import search_order
from world_model.inference import AudioObservation, SourceInference
from world_model.inference_options import InferenceOptions, preset
from world_model.maps import GridMap
from world_model.pdsg import SceneGraph
from world_model.places import PlacesGraph

EngineParts = tuple[GridMap, SceneGraph, PlacesGraph]


@pytest.fixture(scope="module")
def engine_parts(example_scene: Scene) -> EngineParts:
    grid = rasterize(example_scene, 0.05)
    places = PlacesGraph.build(grid, 0.25)
    objects = scene_objects(example_scene, default_traits())
    graph = SceneGraph.build(grid, places, {r.id: r.type for r in example_scene.rooms}, objects, {})
    return grid, graph, places


def viewpoint(places: PlacesGraph, room: str) -> tuple[float, float]:
    p = places.places[places.viewpoints[room]]
    return (p.x, p.y)


def test_a_partial_scan_skips_the_headings_already_seen(engine_parts: EngineParts) -> None:
    _, graph, places = engine_parts
    xy = viewpoint(places, "living_room")
    yaw = 0.0
    inf = SourceInference(graph, places, preset("partial-scan"))
    # Nothing seen yet: the scan turns to the last slice showing new floor.
    fresh = inf.scan_plan("living_room", xy, yaw)
    assert fresh > 180.0
    # Looks (nothing there) at the headings of slices 4..8 of a left turn from yaw 0.
    for k in range(4, 9):
        inf.view_seen(xy, yaw + math.radians(45.0 * k))
    partial = inf.scan_plan("living_room", xy, yaw)
    assert partial <= 135.0, "the slices already looked at must not be turned through again"
    # Everything seen: no turn at all.
    for k in range(1, 4):
        inf.view_seen(xy, yaw + math.radians(45.0 * k))
    assert inf.scan_plan("living_room", xy, yaw) == 0.0
    # The paper's scan is always a full turn, whatever was seen.
    paper = SourceInference(graph, places, preset("paper"))
    for k in range(1, 9):
        paper.view_seen(xy, yaw + math.radians(45.0 * k))
    assert paper.scan_plan("living_room", xy, yaw) == 360.0


def test_a_glimpse_through_a_door_lowers_that_room(engine_parts: EngineParts) -> None:
    grid, graph, places = engine_parts
    # A door place between the hallway and the kitchen, looking into the kitchen.
    door = next(
        p for p in places.places if p.door is not None and set(p.door) == {"hallway", "kitchen"}
    )
    kx, ky = viewpoint(places, "kitchen")
    yaw = math.atan2(ky - door.y, kx - door.x)
    k = graph.room_ids.index("kitchen")
    glimpse = SourceInference(graph, places, preset("glimpses"))
    before = glimpse.posterior().copy()
    after = glimpse.view_seen((door.x, door.y), yaw)
    assert after[k] < 0.9 * before[k], "the glimpsed kitchen must become less likely"
    assert not glimpse.checked[k], "a glimpse lowers the room, it does not clear it"
    # Rooms the look did not see keep their ratios.
    unseen = [i for i, r in enumerate(grid.room_ids) if r not in ("kitchen", "hallway")]
    assert unseen
    ratios = after[unseen] / before[unseen]
    assert np.allclose(ratios, ratios[0])
    # Without the option the look changes nothing.
    paper = SourceInference(graph, places, preset("paper"))
    assert np.allclose(paper.view_seen((door.x, door.y), yaw), before)


def test_the_order_counts_what_a_scan_costs() -> None:
    # Two rooms as far away; B is a little likelier but its scan takes a full turn
    # (24 steps), A was mostly seen already (3 steps to finish).
    probs = np.array([0.45, 0.55])
    c0 = np.array([20.0, 20.0])
    cb = np.array([[0.0, 20.0], [20.0, 0.0]])
    scan = np.array([3.0, 24.0])
    assert search_order.expected_time_order(probs, c0, cb, scan) == [0, 1]
    # A constant scan cost (expected_time's 3 m) sends it to the likelier room first.
    assert search_order.expected_time_order(probs, c0, cb, 3.0) == [1, 0]
    assert search_order.expected_time([0, 1], probs, c0, cb, scan) < search_order.expected_time(
        [1, 0], probs, c0, cb, scan
    )


def test_step_costs_count_turns_and_what_is_left_to_scan(engine_parts: EngineParts) -> None:
    _, graph, places = engine_parts
    opts = replace(preset("search"), order="expected_steps")
    inf = SourceInference(graph, places, opts)
    rooms = [graph.room_ids.index("kitchen"), graph.room_ids.index("bedroom")]
    start = viewpoint(places, "hallway")
    c0, cb, scan = inf.step_costs(start, rooms, 0.0)
    paths = places.paths_to_rooms(*start)
    # Driving costs at least its forward steps; scans start as full turns (24 steps).
    assert c0[0] >= paths["kitchen"].length / opts.forward_m
    assert np.allclose(scan, 360.0 / opts.turn_deg)
    assert cb.shape == (2, 2)
    # Once most of the kitchen was seen, its scan costs fewer steps than the bedroom's.
    xy = viewpoint(places, "kitchen")
    for k in range(8):
        inf.view_seen(xy, math.radians(45.0 * k + 10.0))
    _, _, scan = inf.step_costs(start, rooms, 0.0)
    assert scan[0] < scan[1]


def test_a_repeated_sound_re_infers_from_where_it_was_heard(engine_parts: EngineParts) -> None:
    _, graph, places = engine_parts
    inf = SourceInference(graph, places, replace(InferenceOptions(), label="none"))
    first = viewpoint(places, "living_room")
    later = viewpoint(places, "hallway")
    target = "bedroom"
    b_first = places.paths_to_rooms(*first)[target].initial_bearing
    b_later = places.paths_to_rooms(*later)[target].initial_bearing
    assert b_first is not None and b_later is not None
    # The alarm sounds again, heard from the hallway in the direction of the bedroom's
    # path from there: the new bearing from the new position decides.
    inf.observe_audio(AudioObservation(EmergencyClass.FIRE, first, b_first + math.pi, 0.1))
    post = inf.observe_audio(AudioObservation(EmergencyClass.FIRE, later, b_later, 0.1))
    i = graph.room_ids.index(target)
    assert inf.directions[-1].robot_xy == later
    assert inf.directions[-1].room_bearings[i] == pytest.approx(b_later)
    assert post[i] == pytest.approx(post.max())


def test_a_fire_is_looked_for_near_the_objects_that_cause_fires(engine_parts: EngineParts) -> None:
    _, graph, places = engine_parts
    start = viewpoint(places, "living_room")
    found = SourceInference(graph, places, preset("object-views"))
    floor = SourceInference(graph, places, preset("all"))
    for inf in (found, floor):
        inf.observe_audio(AudioObservation(EmergencyClass.FIRE, start, None))
    range_m = found.options.object_range_m
    cooker = next(o for o in graph.objects if o.id == "stove_0")
    # The first scan of the kitchen is made within a good view's reach of the cooker,
    # not from the room's most open spot.
    spot = found.target_of("kitchen", start)
    assert spot is not None and math.dist(spot, cooker.position) <= range_m
    assert floor.target_of("kitchen", start) == viewpoint(places, "kitchen")
    # A scan from the kitchen's far end, out of reach of the cooker, leaves the kitchen
    # open and sends the next scan to the cooker.
    far = max(
        (p for p in places.places if p.room == "kitchen"),
        key=lambda p: math.dist((p.x, p.y), cooker.position),
    )
    table = (far.x, far.y)
    assert math.dist(table, cooker.position) > range_m + 1.0
    k = graph.room_ids.index("kitchen")
    found.room_checked("kitchen", 1.0, table)
    assert not found.checked[k]
    nxt = found.target_of("kitchen", table)
    assert nxt is not None and math.dist(nxt, cooker.position) <= range_m
    # The floor search counts the same scan as having seen the kitchen's floor.
    floor.room_checked("kitchen", 1.0, table)
    assert found.posterior()[k] > floor.posterior()[k]
    # A fall is still looked for on the floor: the option is for object-grounded classes.
    fall = SourceInference(graph, places, preset("object-views"))
    fall.observe_audio(AudioObservation(EmergencyClass.FALL, start, None))
    assert fall.target_of("kitchen", start) == viewpoint(places, "kitchen")

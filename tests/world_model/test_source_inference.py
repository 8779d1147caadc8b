"""The inference engine on the example home: the paper's update, hand-checked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from interfaces.messages import EmergencyClass
from robot_app.launch import default_traits, scene_objects
from sim_backend.raster import rasterize
from sim_backend.scene import Scene
from world_model.inference import AudioObservation, SourceInference
from world_model.inference_options import preset
from world_model.pdsg import SceneGraph
from world_model.places import PlacesGraph

HEAT = {
    "hallway": 0.05,
    "living_room": 0.2,
    "kitchen": 0.15,
    "office": 0.3,
    "bedroom_2": 0.1,
    "bedroom": 0.1,
    "bathroom": 0.1,
}

EngineParts = tuple[SceneGraph, PlacesGraph]


@pytest.fixture(scope="module")
def engine_parts(example_scene: Scene) -> EngineParts:
    grid = rasterize(example_scene, 0.05)
    places = PlacesGraph.build(grid, 0.25)
    graph = SceneGraph.build(
        grid,
        places,
        {r.id: r.type for r in example_scene.rooms},
        scene_objects(example_scene, default_traits()),
        HEAT,
    )
    return graph, places


def test_fall_heard_from_the_east_matches_the_paper_update(engine_parts: EngineParts) -> None:
    graph, places = engine_parts
    inf = SourceInference(graph, places, preset("paper"))
    robot = (1.5, 1.5)  # living room; its door to the hallway is to the east
    post = inf.observe_audio(
        AudioObservation(
            EmergencyClass.FALL, robot, direction=math.radians(20), sigma=math.radians(15)
        )
    )
    rooms = inf.room_ids
    p = dict(zip(rooms, post, strict=True))
    assert math.isclose(sum(post), 1.0)
    # By hand: uniform prior × P(Ag|r) × step(0.99 through the east door / 0.01 otherwise).
    bearings = inf.bearings(places.paths_to_rooms(*robot))
    hit = {
        r: (
            np.isnan(b)
            or abs((b - math.radians(20) + math.pi) % (2 * math.pi) - math.pi) <= math.radians(45)
        )
        for r, b in zip(rooms, bearings, strict=True)
    }
    assert not hit["kitchen"] and hit["office"] and hit["living_room"]
    expected = {r: HEAT[r] * (0.99 if hit[r] else 0.01) for r in rooms}
    z = sum(expected.values())
    for r in rooms:
        assert p[r] == pytest.approx(expected[r] / z, rel=1e-9)
    assert inf.next_room(robot) == "office"


def test_a_checked_room_is_lowered_and_the_search_moves_on(engine_parts: EngineParts) -> None:
    graph, places = engine_parts
    inf = SourceInference(graph, places, preset("paper"))
    robot = (1.5, 1.5)
    before = dict(
        zip(
            inf.room_ids,
            inf.observe_audio(AudioObservation(EmergencyClass.FALL, robot, math.radians(20))),
            strict=True,
        )
    )
    after = dict(zip(inf.room_ids, inf.room_checked("office"), strict=True))
    assert after["office"] == pytest.approx(
        before["office"] * 0.1 / (1 - before["office"] * 0.9), rel=1e-9
    )
    assert inf.next_room(robot) != "office"
    for room in inf.room_ids:
        inf.room_checked(room)
    assert inf.next_room(robot) is None  # every room cleared: the tree reports all clear


def test_ablations_and_object_grounding(engine_parts: EngineParts) -> None:
    graph, places = engine_parts
    robot = (1.5, 1.5)
    east = math.radians(20)
    no_dir = SourceInference(graph, places, preset("no-direction"))
    p = dict(
        zip(
            no_dir.room_ids,
            no_dir.observe_audio(AudioObservation(EmergencyClass.FALL, robot, east)),
            strict=True,
        )
    )
    assert p["kitchen"] == pytest.approx(HEAT["kitchen"] / sum(HEAT.values()))
    no_label = SourceInference(graph, places, preset("no-label"))
    p = dict(
        zip(
            no_label.room_ids,
            no_label.observe_audio(AudioObservation(EmergencyClass.FALL, robot, east)),
            strict=True,
        )
    )
    assert p["office"] == pytest.approx(p["bathroom"])  # only the direction separates rooms
    fire = SourceInference(graph, places, preset("paper"))
    p = dict(
        zip(
            fire.room_ids,
            fire.observe_audio(AudioObservation(EmergencyClass.FIRE, robot, None)),
            strict=True,
        )
    )
    # The kitchen holds the stove, toaster, skillet, kettle and microwave.
    assert max(p, key=p.__getitem__) == "kitchen" and fire.grounding == "objects:fire"


def test_an_uncertain_direction_widens_the_step(engine_parts: EngineParts) -> None:
    graph, places = engine_parts
    robot = (1.5, 1.5)
    north = math.radians(90)  # towards the kitchen door, 70° from the hallway door
    sure = SourceInference(graph, places, preset("paper"))
    p_sure = dict(
        zip(
            sure.room_ids,
            sure.observe_audio(
                AudioObservation(EmergencyClass.FALL, robot, north, sigma=math.radians(10))
            ),
            strict=True,
        )
    )
    vague = SourceInference(graph, places, preset("paper"))
    p_vague = dict(
        zip(
            vague.room_ids,
            vague.observe_audio(
                AudioObservation(EmergencyClass.FALL, robot, north, sigma=math.radians(60))
            ),
            strict=True,
        )
    )
    assert p_sure["kitchen"] > p_sure["office"] * 5
    assert p_vague["office"] > p_vague["kitchen"]  # a ±120° estimate no longer rules the office out

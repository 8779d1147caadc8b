"""Reading scene files: a user's own home must fail clearly, naming the bad field."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from sim_backend.raster import rasterize
from sim_backend.scene import SceneError, load_scene, parse_scene, save_scene
from tests.conftest import EXAMPLE_HOME


def _doc() -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(EXAMPLE_HOME.read_text())
    return doc


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda d: d.update(format="something-else"), "format: expected 'homeemergency-scene'"),
        (lambda d: d.update(version=99), "version: 99 is newer"),
        (lambda d: d["rooms"][2].update(type="garage"), "rooms[2].type: 'garage' is not one of"),
        (
            lambda d: d["rooms"][1]["polygons"][0].__setitem__(slice(None), [[0, 0], [1, 1]]),
            "rooms[1].polygons[0]: needs at least 3 points",
        ),
        (
            lambda d: d["doors"][0].update(rooms=["kitchen", "attic"]),
            "doors[0].rooms: unknown room 'attic'",
        ),
        (
            lambda d: d["doors"][3].update(segment=[[7.0, 5.5], [7.2, 5.5]]),
            "doors[3].segment: opening is 0.20 m wide",
        ),
        (
            lambda d: d["objects"][4].update(position=[1.0, "x"]),
            "objects[4].position[1]: expected a number",
        ),
        (lambda d: d["objects"][0].update(room="garage"), "objects[0].room: unknown room 'garage'"),
        (
            lambda d: d["objects"][2].update(traits={"fire": 1.5}),
            "objects[2].traits.fire: expected a probability",
        ),
        (lambda d: d["objects"].append(dict(d["objects"][0])), "duplicate id 'stove_0'"),
    ],
)
def test_bad_field_is_named(mutate: Callable[[dict[str, Any]], None], expected: str) -> None:
    doc = _doc()
    mutate(doc)
    with pytest.raises(
        SceneError, match=expected.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(")
    ):
        parse_scene(doc)


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "home.json"
    bad.write_text("{ not json")
    with pytest.raises(SceneError, match=r"home.json: not valid JSON \(line 1"):
        load_scene(bad)
    with pytest.raises(SceneError, match="cannot read scene file"):
        load_scene(tmp_path / "missing.json")


def test_round_trip_and_maps(tmp_path: Path) -> None:
    scene = load_scene(EXAMPLE_HOME)
    out = tmp_path / "copy.json"
    save_scene(scene, out)
    again = load_scene(out)
    assert again == scene
    grid = rasterize(scene, 0.05)
    # Every room is reachable from the hallway by a robot of radius 0.25 m.
    dist, _ = grid.distance_field(5.25, 2.0, 0.25)
    for room in scene.room_ids:
        assert (dist[grid.room_mask(room)] < 1e9).any(), room
    # A wall between two rooms is blocked; the door opening in it is not.
    assert not grid.is_free(4.5, 3.5)
    assert grid.is_free(4.5, 2.45)

"""P-DSG persistence: versioned JSON, atomic saves, a ``.bak`` that survives corruption."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from robot_app.launch import scene_objects
from sim_backend.raster import rasterize
from sim_backend.scene import Scene
from world_model.pdsg import GRAPH_VERSION, GraphFileError, SceneGraph
from world_model.places import PlacesGraph
from world_model.traits import TableTraitProvider

HEATMAP = {"kitchen": 0.4, "living_room": 0.3, "office": 0.1, "bedroom": 0.2}


@pytest.fixture(scope="module")
def graph(example_scene: Scene) -> SceneGraph:
    grid = rasterize(example_scene, 0.05)
    places = PlacesGraph.build(grid, 0.25)
    objects = scene_objects(example_scene, TableTraitProvider.from_yaml())
    room_types = {r.id: r.type for r in example_scene.rooms}
    return SceneGraph.build(grid, places, room_types, objects, HEATMAP)


def test_build_uses_layered_symbols_and_probabilistic_agent_edges(
    graph: SceneGraph, example_scene: Scene
) -> None:
    assert [r.symbol for r in graph.rooms] == [f"R{i}" for i in range(len(example_scene.rooms))]
    assert [o.symbol for o in graph.objects] == [f"O{i}" for i in range(len(example_scene.objects))]
    assert all(p.symbol.startswith("p") for p in graph.places)
    person = graph.person()
    assert person.symbol == "a0"
    assert sum(person.room_probs.values()) == pytest.approx(1.0)
    assert person.room_probs["kitchen"] > person.room_probs["office"]
    # Rooms missing from the heatmap get no probability, but they keep an edge.
    assert set(person.room_probs) == set(example_scene.room_ids)
    assert any(e.kind == "door" for e in graph.intra_edges)
    stove = next(o for o in graph.objects if o.id == "stove_0")
    assert {e.target for e in graph.inter_edges if e.source == stove.symbol} >= {
        graph.room("kitchen").symbol
    }


def test_save_load_round_trip_on_the_example_home(graph: SceneGraph, tmp_path: Path) -> None:
    path = tmp_path / "pdsg.json"
    graph.save(path)
    doc = json.loads(path.read_text(encoding="utf-8"))
    assert doc["format"] == "homeemergency-pdsg" and doc["version"] == GRAPH_VERSION
    loaded = SceneGraph.load(path)
    assert loaded.to_json() == graph.to_json()
    assert loaded.objects_in("kitchen") == graph.objects_in("kitchen")
    assert loaded.person().room_probs == graph.person().room_probs


def test_a_corrupted_file_is_a_clear_error_and_the_backup_is_used(
    graph: SceneGraph, tmp_path: Path
) -> None:
    path = tmp_path / "pdsg.json"
    first = SceneGraph(rooms=graph.rooms[:2], agents=graph.agents)
    first.save(path)
    graph.save(path)  # the first graph is now the .bak
    assert path.with_suffix(".json.bak").exists()
    path.write_text('{"format": "homeemergency-pdsg", "vers', encoding="utf-8")
    with pytest.raises(GraphFileError, match="corrupted"):
        SceneGraph.load(path)
    assert SceneGraph.load_or_backup(path).to_json() == first.to_json()
    # Saving over the corrupted file must not replace the last good backup with it.
    graph.save(path)
    assert SceneGraph.load(path.with_suffix(".json.bak")).to_json() == first.to_json()


def test_corrupted_without_backup_raises(tmp_path: Path) -> None:
    path = tmp_path / "pdsg.json"
    path.write_bytes(b"\x00\xff garbage")
    with pytest.raises(GraphFileError, match=str(path.name)):
        SceneGraph.load_or_backup(path)


def test_a_newer_version_is_refused_by_name(graph: SceneGraph, tmp_path: Path) -> None:
    path = tmp_path / "pdsg.json"
    doc = graph.to_json()
    doc["version"] = GRAPH_VERSION + 1
    path.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(GraphFileError, match="newer"):
        SceneGraph.load(path)


def test_a_malformed_field_is_named(graph: SceneGraph) -> None:
    doc = graph.to_json()
    del doc["rooms"][0]["centroid"]
    with pytest.raises(GraphFileError, match="centroid"):
        SceneGraph.from_json(doc)
    with pytest.raises(GraphFileError, match="not a homeemergency-pdsg"):
        SceneGraph.from_json({"format": "something-else", "version": 1})


def test_an_interrupted_save_leaves_the_old_file_and_no_partial_one(
    graph: SceneGraph, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "pdsg.json"
    small = SceneGraph(rooms=graph.rooms[:1], agents=graph.agents)
    small.save(path)
    before = path.read_bytes()

    real_replace = os.replace

    def power_cut(src: str, dst: str | Path) -> None:
        # The backup goes through; the new graph is fully written but never renamed in.
        if Path(dst) == path:
            raise OSError("disk gone")
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", power_cut)  # interfaces.files renames through os
    with pytest.raises(OSError, match="disk gone"):
        graph.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert SceneGraph.load(path).to_json() == small.to_json()
    leftovers = [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]
    assert not leftovers
    assert SceneGraph.load(path.with_suffix(".json.bak")).to_json() == small.to_json()

"""Exploration: the P-DSG's objects come from what the camera saw, and only from that."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from interfaces.action import ActionClient, ActionServer
from interfaces.backend import ZenohBackend
from interfaces.messages import EXPLORE, ErrorCode, ExploreGoal, ExploreResult, SkillAck, decode
from interfaces.session import payload_bytes
from robot_app.config import AppConfig, ConfigError, load_config
from robot_app.explore import (
    Exploration,
    cache_key,
    cached_graph,
    exploration_episode,
    explore_settings,
    run_exploration,
)
from robot_app.launch import Stack, new_stack, start_backend
from sim_backend.camera import Item, footprint_distance
from sim_backend.scene import Scene, SceneObject, load_scene, parse_scene
from skills.explore import (
    ExploreSettings,
    ExploreSkill,
    ObjectMap,
    object_points,
)
from skills.navigate import NavigateSkill
from world_model.maps import GridMap
from world_model.pdsg import SceneGraph
from world_model.places import PlacesGraph
from world_model.traits import TableTraitProvider

EXAMPLE_HOME = Path(__file__).resolve().parents[2] / "sim_backend" / "homes" / "example_home.json"
# Objects no camera can see: a safe shut inside the wardrobe, a flat rug (drawn as nothing).
HIDDEN = [
    {
        "id": "safe_0",
        "category": "safe",
        "room": "bedroom",
        "position": [9.65, 7.0],
        "size": [0.3, 0.3],
        "height": 1.0,
        "yaw": 0.0,
    },
    {
        "id": "rug_0",
        "category": "rug",
        "room": "living_room",
        "position": [2.0, 3.4],
        "size": [1.5, 1.0],
        "height": 0.0,
        "yaw": 0.0,
    },
]


def home_with_hidden_objects() -> Scene:
    doc = json.loads(EXAMPLE_HOME.read_text(encoding="utf-8"))
    doc["objects"].extend(HIDDEN)
    return parse_scene(doc)


@pytest.fixture(scope="module")
def explored(tmp_path_factory: pytest.TempPathFactory) -> tuple[Scene, Exploration, Path]:
    """One exploration of the example home (plus hidden objects), over Zenoh, saved."""
    scene = home_with_hidden_objects()
    out = tmp_path_factory.mktemp("state") / "pdsg.json"
    return scene, run_exploration(scene, AppConfig(), out), out


def _item(o: SceneObject) -> Item:
    return Item(o.id, o.category, o.position, o.size, o.height, o.yaw)


def test_exploration_finds_most_visible_objects_where_they_are(
    explored: tuple[Scene, Exploration, Path],
) -> None:
    scene, run, _ = explored
    truth = {o.id: o for o in scene.objects if o.id not in {h["id"] for h in HIDDEN}}
    found = {o.id: o for o in run.graph.objects if o.id in truth}
    assert len(found) >= 0.9 * len(truth), sorted(set(truth) - set(found))
    # Near the true centre, or on the object itself when only an end of it was in view.
    far = {
        i: round(math.dist(o.position, truth[i].position), 2)
        for i, o in found.items()
        if math.dist(o.position, truth[i].position) > 0.5
        and footprint_distance(_item(truth[i]), *o.position) > 0.15
    }
    assert not far, far
    for i, o in found.items():
        assert o.category == truth[i].category
        assert o.room == truth[i].room
        assert o.source == "observed"
    assert run.result.rooms_visited and not run.result.rooms_unreachable
    assert sorted(run.result.rooms_visited) == sorted(scene.room_ids)


def test_objects_the_camera_cannot_see_never_enter_the_graph(
    explored: tuple[Scene, Exploration, Path],
) -> None:
    scene, run, _ = explored
    ids = {o.id for o in run.graph.objects}
    assert not ids & {h["id"] for h in HIDDEN}
    assert ids <= {o.id for o in scene.objects}
    assert not {o.category for o in run.graph.objects} & {"safe", "rug"}


def test_footprints_and_heights_come_from_the_points(
    explored: tuple[Scene, Exploration, Path],
) -> None:
    scene, run, _ = explored
    truth = {o.id: o for o in scene.objects}
    bed = next(o for o in run.graph.objects if o.id == "bed_0")
    assert bed.size == pytest.approx(truth["bed_0"].size, abs=0.15)
    assert bed.height == pytest.approx(truth["bed_0"].height, abs=0.05)


def test_traits_come_from_the_trait_provider(explored: tuple[Scene, Exploration, Path]) -> None:
    _, run, _ = explored
    table = TableTraitProvider.from_yaml()
    for o in run.graph.objects:
        assert o.traits == table.traits(o.category)
    stove = next(o for o in run.graph.objects if o.category == "stove")
    sofa = next(o for o in run.graph.objects if o.category == "sofa")
    assert stove.traits["fire"] > sofa.traits["fire"]


def test_the_graph_is_saved_in_the_state_dir_and_loads_back(
    explored: tuple[Scene, Exploration, Path],
) -> None:
    scene, run, out = explored
    assert run.result.saved_to == str(out)
    loaded = SceneGraph.load(out)
    assert loaded.to_json() == run.graph.to_json()
    assert loaded.room_ids == scene.room_ids
    assert sum(loaded.person().room_probs.values()) == pytest.approx(1.0)
    assert len(loaded.places) > len(loaded.rooms)


# --- the skill on its own, over Zenoh ------------------------------------------------------


@dataclass
class SkillRig:
    stack: Stack
    client: ActionClient[ExploreGoal, ExploreResult]
    backend: ZenohBackend
    grid: GridMap


@pytest.fixture(scope="module")
def rig(example_scene: Scene) -> Iterator[SkillRig]:
    stack = new_stack()
    start_backend(stack, example_scene, exploration_episode(example_scene))
    backend = ZenohBackend(stack.session, stack.keys)
    skill = ExploreSkill(
        backend,
        NavigateSkill(backend),
        ExploreSettings(scan_deg=90.0),
        TableTraitProvider.from_yaml(),
    )
    stack.parts.append(ActionServer(stack.session, stack.keys, EXPLORE, skill.execute))
    client = ActionClient(stack.session, stack.keys, EXPLORE)
    stack.parts.append(client)
    assert client.wait_for_server(5.0)
    from world_model.maps import grid_from_info

    yield SkillRig(stack, client, backend, grid_from_info(backend.info()))
    stack.close()


def test_explore_goal_over_zenoh_returns_a_graph(rig: SkillRig) -> None:
    result = rig.client.wait(rig.client.send(ExploreGoal(rooms=["kitchen"]), 60.0), 60.0)
    assert result.status == "succeeded" and result.data is not None, result.message
    assert result.data.rooms_visited == ["kitchen"]
    assert result.data.graph is not None
    graph = SceneGraph.from_json(result.data.graph)
    assert "stove_0" in {o.id for o in graph.objects}
    assert result.data.saved_to is None  # no state path configured: nothing written


def test_bad_explore_goals_fail_with_a_typed_error(rig: SkillRig) -> None:
    # A peer's goal whose rooms are a string, not a list: rejected, naming the field.
    goal = {"schema": "skill_goal/1", "goal_id": "g1", "skill": "explore", "deadline": 1e12}
    goal["params"] = {"schema": "explore_goal/1", "rooms": "kitchen"}
    keys = rig.stack.keys
    replies = list(
        rig.stack.session.get(keys.skill_goal("explore"), payload=json.dumps(goal), timeout=5.0)
    )
    assert len(replies) == 1 and replies[0].ok is not None
    ack = decode(SkillAck, payload_bytes(replies[0].ok))
    assert not ack.accepted and ack.code == ErrorCode.INVALID_GOAL and "params.rooms" in ack.message
    unknown = rig.client.wait(rig.client.send(ExploreGoal(rooms=["attic"]), 10.0), 10.0)
    assert unknown.code == ErrorCode.INVALID_GOAL and "attic" in unknown.message


def test_back_projected_points_lie_on_the_object(rig: SkillRig, example_scene: Scene) -> None:
    frame = rig.backend.semantic_frame()
    seen = object_points(frame, min_pixels=20)
    assert seen, "the start pose should face some furniture"
    truth = {o.id: o for o in example_scene.objects}
    for obj_id, (category, pts) in seen.items():
        o = truth[obj_id]
        assert category == o.category
        # Axis-aligned boxes in the example home: every point is on or in the footprint.
        half = np.array(o.size) / 2 + 0.03
        assert np.all(np.abs(pts[:, :2] - np.array(o.position)) <= half), obj_id
        assert np.all((pts[:, 2] >= -0.03) & (pts[:, 2] <= o.height + 0.03)), obj_id


def test_object_map_needs_enough_pixels(rig: SkillRig) -> None:
    frame = rig.backend.semantic_frame()
    picky = ObjectMap(ExploreSettings(min_pixels=10_000))
    assert picky.observe(frame) == 0 and len(picky) == 0
    keen = ObjectMap(ExploreSettings(min_pixels=1))
    assert keen.observe(frame) > 0
    places = PlacesGraph.build(rig.grid, 0.25)
    nodes = keen.objects(rig.grid, places, TableTraitProvider.from_yaml())
    assert all(n.room in rig.grid.room_ids for n in nodes)


# --- settings and the cache -------------------------------------------------------------------


def test_settings_are_validated_by_field() -> None:
    with pytest.raises(ValueError, match="min_pixels"):
        ExploreSettings(min_pixels=0)
    with pytest.raises(ConfigError, match="explore.leg_steps"):
        explore_settings(load_config(overrides={"explore.leg_steps": 0}))
    assert explore_settings(load_config(overrides={"explore.scan_deg": 180})).scan_deg == 180.0


def test_cached_graph_explores_each_home_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, example_scene: Scene
) -> None:
    from robot_app import explore

    calls: list[Path] = []
    small = SceneGraph()

    def fake_explore(scene: Scene, cfg: AppConfig, graph_path: Path) -> SceneGraph:
        calls.append(graph_path)
        small.save(graph_path)
        return small

    monkeypatch.setattr(explore, "explore_scene", fake_explore)
    scene_file = tmp_path / "home.json"
    scene_file.write_bytes(EXAMPLE_HOME.read_bytes())
    cfg = AppConfig()
    cached_graph(scene_file, cfg, tmp_path / "cache")
    cached_graph(scene_file, cfg, tmp_path / "cache")
    assert len(calls) == 1
    # Changing the file's content (or a setting that shapes the graph) explores again.
    key = cache_key(scene_file, cfg)
    doc = json.loads(scene_file.read_text(encoding="utf-8"))
    doc["objects"] = doc["objects"][:-1]
    scene_file.write_text(json.dumps(doc), encoding="utf-8")
    assert cache_key(scene_file, cfg) != key
    cached_graph(scene_file, cfg, tmp_path / "cache")
    assert len(calls) == 2
    assert cache_key(scene_file, load_config(overrides={"explore.min_pixels": 3})) != cache_key(
        scene_file, cfg
    )
    # A damaged cache entry is rebuilt, not trusted.
    calls[-1].write_text("{ not json", encoding="utf-8")
    cached_graph(scene_file, cfg, tmp_path / "cache")
    assert len(calls) == 3
    assert load_scene(scene_file).name == example_scene.name


def test_explore_command_saves_prints_and_draws(
    explored: tuple[Scene, Exploration, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import argparse

    from robot_app import explore

    scene, run, _ = explored
    scene_file = tmp_path / "home.json"
    scene_file.write_text(json.dumps(scene.to_json()), encoding="utf-8")

    def replay(s: Scene, cfg: AppConfig, graph_path: Path, progress: bool) -> Exploration:
        run.graph.save(graph_path)  # what the skill does; the exploration itself is tested above
        return run

    monkeypatch.setattr(explore, "run_exploration", replay)
    parser = argparse.ArgumentParser()
    explore.add_arguments(parser)
    args = parser.parse_args(["--scene", str(scene_file), "--state-dir", str(tmp_path / "st")])
    assert explore.main(args, AppConfig()) == 0
    out = capsys.readouterr().out
    seen = len({o.id for o in run.graph.objects})
    assert f"Seen {seen} of the scene's {len(scene.objects)} objects; not seen: " in out
    assert "safe_0" in out.rsplit("not seen:", 1)[1]
    assert "kitchen" in out and "places" in out
    assert SceneGraph.load(tmp_path / "st" / "pdsg.json").to_json() == run.graph.to_json()
    assert (tmp_path / "st" / "pdsg.png").read_bytes()[:4] == b"\x89PNG"


def test_evaluate_seeds_parse_or_fail_clearly() -> None:
    from robot_app.explore import parse_seeds

    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("1, 4,9") == [1, 4, 9]
    with pytest.raises(ConfigError, match="--evaluate 'x'"):
        parse_seeds("x")

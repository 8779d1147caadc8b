"""The episode generator: protocol split, valid placements, determinism, file round trip."""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import time
from pathlib import Path

import pytest

from sim_backend.episode import Episode, EpisodeError, load_episodes, save_episodes
from sim_backend.episodegen import generate_episodes, main, split_counts
from sim_backend.homegen import generate_home
from sim_backend.raster import rasterize
from sim_backend.scene import FIRE_SOURCES, Scene


@pytest.fixture(scope="module")
def scenes() -> list[tuple[str, Scene]]:
    return [(f"scenes/home_{i:03d}.json", generate_home(40 + i, f"home_{i:03d}")) for i in range(3)]


@pytest.fixture(scope="module")
def episodes(scenes: list[tuple[str, Scene]]) -> list[Episode]:
    return generate_episodes(scenes, 96, seed=11)


def test_split_is_exact_and_even_over_homes(episodes: list[Episode]) -> None:
    cells = collections.Counter((e.emergency_class, e.positive) for e in episodes)
    assert cells == {(c, p): 24 for c in ("fall", "fire") for p in (True, False)}
    per_home = collections.Counter(e.scene for e in episodes)
    assert set(per_home.values()) == {32}
    fires = [e for e in episodes if e.emergency_class == "fire"]
    fire_patterns = collections.Counter(e.audio.pattern for e in fires)
    assert fire_patterns == {"periodic": 16, "aperiodic": 16, "semi_periodic": 16}
    assert len({e.id for e in episodes}) == len(episodes)
    assert split_counts(1152) == [288] * 4
    assert split_counts(10) == [3, 3, 2, 2]


def test_split_counts_for_uneven_counts(scenes: list[tuple[str, Scene]]) -> None:
    eps = generate_episodes(scenes[:2], 7, seed=3)
    cells = collections.Counter((e.emergency_class, e.positive) for e in eps)
    assert sorted(cells.values(), reverse=True) == [2, 2, 2, 1]


def test_sources_sit_on_free_floor_or_at_a_fire_object(
    scenes: list[tuple[str, Scene]], episodes: list[Episode]
) -> None:
    by_path = dict(scenes)
    grids = {p: rasterize(s, 0.05) for p, s in scenes}
    for e in episodes:
        scene, grid = by_path[e.scene], grids[e.scene]
        src = e.source
        assert scene.room_at(*src.position) == src.room, e.id
        if src.kind == "fire":
            obj = next(o for o in scene.objects if o.id == src.object_id)
            assert obj.category in FIRE_SOURCES and obj.position == src.position
            assert src.size[0] > obj.size[0] and src.height > obj.height
            continue
        assert src.object_id == ""
        assert grid.is_free(*src.position, radius=0.2), e.id  # not inside furniture
        if src.kind == "person":
            # The whole body lies on free floor in the routine's room.
            for t in (-0.85, 0.0, 0.85):
                px = src.position[0] + math.cos(src.yaw) * t
                py = src.position[1] + math.sin(src.yaw) * t
                assert grid.is_free(px, py, radius=0.2) and grid.room_at(px, py) == src.room
            assert e.audio.sound == "person_fall" and e.audio.pattern == "aperiodic"
            assert "activity" in e.meta


def test_starts_are_free_reachable_and_on_15_degree_steps(
    scenes: list[tuple[str, Scene]], episodes: list[Episode]
) -> None:
    by_path = dict(scenes)
    grids = {p: rasterize(s, 0.05) for p, s in scenes}
    other_room = 0
    for e in episodes:
        x, y, yaw = e.start
        grid = grids[e.scene]
        assert grid.is_free(x, y, radius=0.3), e.id
        steps = math.degrees(yaw) / 15.0
        assert abs(steps - round(steps)) < 1e-4
        assert math.dist((x, y), e.source.position) >= 1.5
        field, _ = grid.distance_field(x, y, 0.25)
        assert math.isfinite(field[grid.to_cell(*by_path[e.scene].room("hallway").centroid())])
        other_room += by_path[e.scene].room_at(x, y) != e.source.room
        assert e.step_budget == 500
        assert sum(e.heatmap.values()) == pytest.approx(1.0, abs=1e-4)
        assert set(e.heatmap) == set(by_path[e.scene].room_ids)
    assert other_room > 0.7 * len(episodes)


def test_negatives_and_fire_audio(episodes: list[Episode]) -> None:
    for e in episodes:
        if e.emergency_class == "fall" and not e.positive:
            assert (e.source.kind, e.audio.sound) in (
                ("box", "box_fall"),
                ("suitcase", "suitcase_fall"),
            )
        if e.emergency_class == "fire":
            assert e.source.kind == ("fire" if e.positive else "alarm")
            assert e.audio.sound in ("smoke_alarm_t3", "low_freq_alarm_520")
            if e.audio.pattern == "semi_periodic":
                stops = e.audio.stop_step is not None
                extra = bool(e.audio.extra_positions) and e.audio.extra_from_step is not None
                assert stops != extra, e.id


def test_periodic_falls_call_for_help(scenes: list[tuple[str, Scene]]) -> None:
    eps = generate_episodes(scenes[:1], 8, seed=2, periodic_falls=True)
    falls = [e for e in eps if e.emergency_class == "fall" and e.positive]
    assert falls
    assert all(e.audio.sound == "help_call" and e.audio.pattern == "periodic" for e in falls)


def test_same_seed_same_episodes_other_seed_differs(
    scenes: list[tuple[str, Scene]], episodes: list[Episode]
) -> None:
    assert generate_episodes(scenes, 96, seed=11) == episodes
    assert generate_episodes(scenes, 96, seed=12) != episodes


def test_round_trip_through_jsonl(tmp_path: Path, episodes: list[Episode]) -> None:
    path = tmp_path / "eps.jsonl"
    save_episodes(episodes, path)
    assert load_episodes(path) == episodes


def test_bad_episode_file_names_the_field(tmp_path: Path, episodes: list[Episode]) -> None:
    doc = episodes[0].to_json()
    doc["source"]["position"] = [1.0, "x"]
    path = tmp_path / "bad.jsonl"
    path.write_text(json.dumps(episodes[1].to_json()) + "\n" + json.dumps(doc) + "\n")
    with pytest.raises(EpisodeError, match=r"bad.jsonl:2: source.position\[1\]"):
        load_episodes(path)


def test_episode_files_in_the_old_vocabulary_still_load(
    tmp_path: Path, episodes: list[Episode]
) -> None:
    """Files written before the one vocabulary say "falls"/"fires": same classes."""
    old = []
    for e in episodes[:4]:
        doc = e.to_json()
        doc["emergency_class"] = {"fall": "falls", "fire": "fires"}[doc["emergency_class"]]
        old.append(json.dumps(doc))
    path = tmp_path / "old.jsonl"
    path.write_text("\n".join(old) + "\n")
    assert load_episodes(path) == episodes[:4]
    doc = episodes[0].to_json()
    doc["emergency_class"] = "flood"
    path.write_text(json.dumps(doc) + "\n")
    with pytest.raises(
        EpisodeError, match="emergency_class: expected one of 'fall', 'fire', got 'flood'"
    ):
        load_episodes(path)


def test_cli_writes_identical_files_and_rejects_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenes_dir = tmp_path / "scenes"
    t0 = time.perf_counter()
    assert (
        main(["generate", "scenes", "--count", "3", "--seed", "4", "--out", str(scenes_dir)]) == 0
    )
    for name in ("a.jsonl", "b.jsonl"):
        out = tmp_path / name
        args = ["generate", "episodes", "--scenes", str(scenes_dir), "--count", "24", "--seed", "9"]
        assert main([*args, "--out", str(out)]) == 0
    print(f"3 homes + 2 x 24 episodes: {time.perf_counter() - t0:.2f} s")
    a, b = (tmp_path / "a.jsonl").read_bytes(), (tmp_path / "b.jsonl").read_bytes()
    assert a == b
    eps = load_episodes(tmp_path / "a.jsonl")
    assert len(eps) == 24
    # Scene paths are relative to the episode file and resolve to the scenes.
    assert all(e.scene_path(tmp_path).is_file() for e in eps)
    capsys.readouterr()
    missing = ["generate", "episodes", "--scenes", str(tmp_path / "nope"), "--out", "x.jsonl"]
    assert main(missing) == 2
    assert "--scenes" in capsys.readouterr().err
    bad_count = ["generate", "episodes", "--scenes", str(scenes_dir), "--count", "0", "--out", "x"]
    assert main(bad_count) == 2
    assert "--count" in capsys.readouterr().err
    assert main(["generate", "scenes", "--count", "-1", "--out", str(tmp_path / "s")]) == 2


def test_a_hand_made_scene_works_too() -> None:
    from sim_backend.scene import load_scene

    scene = load_scene("sim_backend/homes/example_home.json")
    eps = generate_episodes([("example_home.json", scene)], 12, seed=1)
    assert [e.scene for e in eps] == ["example_home.json"] * 12
    fire_ids = {o.id for o in scene.objects}
    assert all(e.source.object_id in fire_ids for e in eps if e.source.kind == "fire")


def test_households_cover_every_profile(scenes: list[tuple[str, Scene]]) -> None:
    from sim_backend.routine import PROFILES

    homes = [scenes[i % len(scenes)][1] for i in range(4)]
    four = [(f"h{i}.json", dataclasses.replace(s, name=f"h{i}")) for i, s in enumerate(homes)]
    eps = generate_episodes(four, 16, seed=5)
    assert {e.meta["household"] for e in eps} == set(PROFILES)


def test_bad_arguments_are_refused(scenes: list[tuple[str, Scene]]) -> None:
    from sim_backend.episodegen import EpisodeSettings

    with pytest.raises(ValueError, match="count"):
        generate_episodes(scenes, 0, seed=1)
    with pytest.raises(ValueError, match="sigma"):
        generate_episodes(scenes, 4, seed=1, sigma=-0.1)
    with pytest.raises(ValueError, match="distractor_p"):
        EpisodeSettings(distractor_p=1.5)
    eps = generate_episodes(scenes[:1], 4, seed=1, settings=EpisodeSettings(step_budget=300))
    assert {e.step_budget for e in eps} == {300}


def test_every_episode_has_a_good_view_of_its_source(
    scenes: list[tuple[str, Scene]], episodes: list[Episode]
) -> None:
    """No episode is one no agent could succeed at: some reachable pose sees the source
    well (success's 4 % of the frame within 3 m)."""
    from sim_backend.metrics import nearest_view

    by_path = dict(scenes)
    grids = {path: rasterize(scene, 0.05) for path, scene in scenes}
    for e in episodes:
        assert nearest_view(by_path[e.scene], grids[e.scene], e) is not None, e.id


def test_a_source_no_pose_can_see_is_not_kept(
    scenes: list[tuple[str, Scene]], episodes: list[Episode]
) -> None:
    from sim_backend.episodegen import EpisodeSettings, _Home
    from sim_backend.routine import Household

    path, scene = scenes[0]
    home = _Home(path, scene, Household.sample(1), EpisodeSettings())
    ep = next(e for e in episodes if e.scene == path and e.emergency_class == "fall")
    assert home.viewable(ep)
    # Far outside the walls: no reachable pose has it within 3 m in line of sight.
    lost = dataclasses.replace(ep, source=dataclasses.replace(ep.source, position=(-40.0, -40.0)))
    assert not home.viewable(lost)


def test_the_nearest_good_view_is_stored_and_reused_only_while_it_holds(
    scenes: list[tuple[str, Scene]],
    episodes: list[Episode],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Measuring an episode reuses the generator's nearest good view instead of searching
    again, gets the same answer, and searches after all where the stored one is stale."""
    from sim_backend import camera, metrics
    from sim_backend.world import SimSettings

    sim = SimSettings()
    cam = camera.CameraModel(width=sim.image_width, height=sim.image_height, hfov_deg=sim.hfov_deg)
    args = (sim.robot_radius, cam, sim.success_min_fraction, sim.success_max_distance, sim.turn_deg)
    by_path = dict(scenes)
    grids = {path: rasterize(scene, sim.map_resolution) for path, scene in scenes}
    save_episodes(episodes[::12], tmp_path / "e.jsonl")
    loaded = load_episodes(tmp_path / "e.jsonl")

    def view(e: Episode, search: bool) -> metrics.ViewGoal | None:
        monkeypatch.setattr(metrics, "_VIEW_CACHE", {})
        if not search:
            monkeypatch.setattr(metrics._ViewSearch, "search", None)
        try:
            return metrics.nearest_view(by_path[e.scene], grids[e.scene], e, *args)
        finally:
            monkeypatch.undo()

    for e in loaded:
        assert metrics.VIEW_META in e.meta, e.id
        searched = view(dataclasses.replace(e, meta={}), search=True)
        assert searched is not None
        assert view(e, search=False) == searched, e.id
        # A stored pose that no longer sees the source (a moved piece of furniture, an
        # edited file) is not trusted.
        record = e.meta[metrics.VIEW_META]
        away = dict(record, yaw=record["yaw"] + math.pi)
        assert view(dataclasses.replace(e, meta={metrics.VIEW_META: away}), True) == searched
        # Nor one found for another start (an edited file).
        x, y, yaw = e.start
        with pytest.raises(TypeError):
            view(dataclasses.replace(e, start=(x, y, yaw + math.pi / 12)), search=False)
        # Nor one found with another camera or map.
        other = dict(record, params=dict(record["params"], resolution=0.1))
        with pytest.raises(TypeError):
            view(dataclasses.replace(e, meta={metrics.VIEW_META: other}), search=False)


def test_a_fall_heard_through_the_home_is_heard_in_consecutive_windows(
    scenes: list[tuple[str, Scene]], episodes: list[Episode]
) -> None:
    """The robot's first listens, 0.5 s apart, hear the same fall through the home.
    A body's second knock dipped or not in the impact check depending on where the
    frames fell, so these two falls were labelled in at most every other window and
    the two-window rule of ``config/triggers.yaml`` never fired: no search began."""
    import yaml

    from perception.detectors import DetectorBank
    from perception.triggers import TriggerRules, TriggerSettings
    from sim_backend.world import SimWorld

    doc = yaml.safe_load((Path(__file__).parents[2] / "config" / "triggers.yaml").read_text())
    by_path = dict(scenes)
    bank = DetectorBank()
    for eid in ("home_001-falls-pos-0003", "home_001-falls-pos-0005"):
        ep = next(e for e in episodes if e.id == eid)
        world = SimWorld(by_path[ep.scene], ep)
        rules = TriggerRules(TriggerSettings.from_dict(doc["triggers"]))
        heard = []
        for _ in range(6):
            world.step("listen")
            pcm, header = world.listen()
            heard.append(rules.match(bank.classify(pcm, header.rate), header.t_start + 4.0))
        assert any(m is not None and m[0] == "fall" for m in heard), eid

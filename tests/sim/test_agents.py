"""Baseline agents on the example home: they act only through world.step and never collide."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from robot_app.demo import demo_episode, example_scene_path
from sim_backend.acoustics import geodesic_length
from sim_backend.agents import BaselineSettings, _Body, run_baseline
from sim_backend.episode import Episode
from sim_backend.raster import rasterize
from sim_backend.scene import Scene, load_scene
from sim_backend.world import SimWorld
from world_model.maps import GridMap


@pytest.fixture(scope="module")
def home() -> tuple[Scene, GridMap]:
    scene = load_scene(example_scene_path())
    return scene, rasterize(scene, 0.05)


def _episodes() -> list[Episode]:
    return [
        demo_episode(True, 7),
        demo_episode(False, 8),
        replace(demo_episode(True, 9), id="fall-b", start=(11.0, 7.5, math.pi)),
    ]


@pytest.mark.parametrize("index", [0, 1, 2])
def test_oracle_sees_the_source(home: tuple[Scene, GridMap], index: int) -> None:
    scene, grid = home
    ep = _episodes()[index]
    result, world = run_baseline("oracle", scene, ep, grid=grid)
    assert result.success and world.seen_step is not None
    assert result.collisions == 0
    assert 0.0 < result.spl <= 1.0


def test_baselines_are_deterministic_and_collision_free(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    cases = (("df", _episodes()[0]), ("oracle", _episodes()[1]), ("random", _episodes()[0]))
    for name, ep in cases:
        r1, w1 = run_baseline(name, scene, ep, grid=grid)
        r2, w2 = run_baseline(name, scene, ep, grid=grid)
        assert w1.actions == w2.actions, name
        assert r1.collisions == 0 and w1.collisions == 0, name
        assert replace(r1, wall_s=0.0) == replace(r2, wall_s=0.0)
        assert r1.steps <= ep.step_budget


def test_df_moves_toward_the_sound(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    ep = demo_episode(True, 7)  # living room start, fall in the office
    _, world = run_baseline("df", scene, ep, grid=grid)
    assert world.actions[0] == "listen"
    src = ep.source.position
    start = geodesic_length(grid, src, ep.start[:2], 0.25)
    # After its first scan, the first 40 moves bring it closer along the geodesic.
    i = world.actions.index("forward")
    x, y, _ = world.trajectory[min(len(world.trajectory) - 1, i + 40)]
    assert geodesic_length(grid, src, (x, y), 0.25) < start - 1.5
    assert world.collisions == 0


def test_random_agent_does_not_listen(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    _, world = run_baseline("random", scene, demo_episode(True, 7), grid=grid)
    assert "listen" not in world.actions


def test_reports_only_confirmed_verdicts(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    for ep in _episodes():
        r, w = run_baseline("df", scene, ep, grid=grid)
        # A report needs confirm_views positive verdicts in a row.
        assert r.reported == (r.outcome == "alert")
        if r.reported:
            assert len(w.reported) >= 2


def test_unknown_agent_is_refused(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    with pytest.raises(ValueError, match="agent"):
        run_baseline("ppo", scene, demo_episode(True, 7), grid=grid)


def test_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="verify_every"):
        BaselineSettings(verify_every=0)


def test_body_never_drives_into_a_wall(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    world = SimWorld(scene, demo_episode(True, 7), grid=grid)
    body = _Body(world, BaselineSettings())
    # Drive straight ahead until blocked: the body refuses the move instead of colliding.
    for _ in range(200):
        if not body.forward():
            break
    assert world.collisions == 0
    assert not body.clear_ahead(world.yaw)

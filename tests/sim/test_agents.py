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
from sim_backend.world import SimSettings, SimWorld
from world_model.confirmation import ConfirmationPolicy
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
    cases = (
        ("df", _episodes()[0]),
        ("oracle", _episodes()[1]),
        ("sweep", _episodes()[0]),
        ("random", _episodes()[0]),
    )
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
    # The exact pseudo-truth: the benchmark's default adds SRP-PHAT-sized noise.
    exact = SimSettings(direction="exact")
    _, world = run_baseline("df", scene, ep, sim=exact, grid=grid)
    assert world.actions[0] == "listen"
    src = ep.source.position
    start = geodesic_length(grid, src, ep.start[:2], 0.25)
    # After its first scan, the first 40 moves bring it closer along the geodesic.
    i = world.actions.index("forward")
    x, y, _ = world.trajectory[min(len(world.trajectory) - 1, i + 40)]
    assert geodesic_length(grid, src, (x, y), 0.25) < start - 1.5
    assert world.collisions == 0


def test_sweep_does_not_listen(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    _, world = run_baseline("sweep", scene, demo_episode(True, 7), grid=grid)
    assert "listen" not in world.actions


def test_random_is_a_random_policy_over_the_actions(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    _, world = run_baseline("random", scene, demo_episode(True, 7), grid=grid)
    counts = {a: world.actions.count(a) for a in ("turn_left", "turn_right", "forward", "listen")}
    # Every action is used (forward only where it is clear), and it never drives into
    # anything: turns and listens come about evenly.
    assert all(n > 0 for n in counts.values()), counts
    assert 0.7 < counts["turn_left"] / counts["listen"] < 1.4, counts
    assert world.collisions == 0
    assert len(world.actions) == world.steps


@pytest.mark.parametrize(("mode", "least"), [("sequential", 2), ("count", 4)])
def test_reports_only_confirmed_verdicts(
    home: tuple[Scene, GridMap], mode: str, least: int
) -> None:
    scene, grid = home
    settings = BaselineSettings(policy=ConfirmationPolicy(mode=mode))
    for ep in _episodes():
        r, w = run_baseline("df", scene, ep, grid=grid, settings=settings)
        # A report needs the policy's verdicts: two agreeing independent views for the
        # sequential test (the default), four agreeing views in a row for the count.
        assert r.reported == (r.outcome == "alert")
        if r.reported:
            assert len(w.reported) >= least


def test_unknown_agent_is_refused(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    with pytest.raises(ValueError, match="agent"):
        run_baseline("a2c", scene, demo_episode(True, 7), grid=grid)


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


def test_first_yes_policy_reports_on_one_verdict(home: tuple[Scene, GridMap]) -> None:
    from world_model.confirmation import FIRST_YES

    scene, grid = home
    ep = demo_episode(True, 7)
    r, w = run_baseline("oracle", scene, ep, grid=grid, settings=BaselineSettings(policy=FIRST_YES))
    assert r.reported and len(w.reported) == 1


def test_a_refused_move_spends_its_step_and_is_counted(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    world = SimWorld(scene, demo_episode(True, 7), grid=grid)
    for _ in range(200):
        if world.step("forward").collided:
            break
    steps = world.steps
    assert world.collisions == 1
    world.step("forward")
    assert world.steps == steps + 1 and world.collisions == 2


def test_an_agent_that_decides_without_acting_is_stopped(home: tuple[Scene, GridMap]) -> None:
    from sim_backend.agents import AgentStuck

    scene, grid = home
    world = SimWorld(scene, demo_episode(True, 7), grid=grid)
    body = _Body(world, BaselineSettings(max_idle=50))
    with pytest.raises(AgentStuck, match="without a step"):
        while True:
            body.tick()


def _open_boundary_home() -> tuple[Scene, list[Episode]]:
    """A generated home with a wide opening (≥ 2.5 m) between two rooms, and episodes."""
    from sim_backend.episodegen import EpisodeSettings, generate_episodes
    from sim_backend.homegen import generate_home

    for seed in range(300, 400):
        home = generate_home(seed)
        if any(d.width >= 2.5 for d in home.doors):
            eps = generate_episodes(
                [("h.json", home)], 4, seed, settings=EpisodeSettings(step_budget=200)
            )
            return home, eps
    raise AssertionError("no home with a wide open boundary in 100 seeds")


@pytest.mark.parametrize("name", ["df", "sweep", "random", "oracle"])
def test_every_agent_ends_on_homes_with_wide_open_boundaries(name: str) -> None:
    scene, eps = _open_boundary_home()
    grid = rasterize(scene, 0.05)
    for ep in eps:
        # The agent must spend its steps or end: a decision loop without steps raises.
        r, w = run_baseline(name, scene, ep, grid=grid, settings=BaselineSettings(max_idle=500))
        assert r.steps <= ep.step_budget
        assert r.outcome in ("alert", "all_clear", "budget_exhausted")
        assert w.collisions == 0


def test_sequential_confirmation_for_a_baseline(home: tuple[Scene, GridMap]) -> None:
    from world_model.confirmation import SEQUENTIAL

    scene, grid = home
    ep = demo_episode(True, 7)
    r, w = run_baseline(
        "oracle", scene, ep, grid=grid, settings=BaselineSettings(policy=SEQUENTIAL)
    )
    # Confirmed from independent views, and the alert is where the person is.
    assert r.outcome == "alert" and r.detected and not r.false_alert
    assert len(w.reported) >= 2

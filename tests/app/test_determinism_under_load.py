"""The same episode gives the same trajectory however loaded the machine is.

Planning is bounded by iterations (not seconds) and the tree's steps wait on
replies, never on a clock, so a CPU hog beside the run changes nothing."""

from __future__ import annotations

import subprocess
import sys

import pytest

from robot_app.config import load_config
from robot_app.demo import demo_episode, example_scene_path
from robot_app.launch import run_episode
from sim_backend.scene import load_scene


@pytest.mark.slow
def test_same_trajectory_under_a_cpu_hog() -> None:
    scene = load_scene(example_scene_path())
    ep = demo_episode(True, 7)
    cfg = load_config(None)
    quiet = run_episode(scene, ep, cfg)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(3)]
    try:
        loaded = run_episode(scene, ep, cfg)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert quiet.world.steps > 0
    assert loaded.world.actions == quiet.world.actions
    assert loaded.world.trajectory == quiet.world.trajectory
    assert (loaded.outcome and loaded.outcome.outcome) == (quiet.outcome and quiet.outcome.outcome)


def test_planner_is_bounded_by_iterations_not_time() -> None:
    import numpy as np

    from skills.planning import OmplPlanner, PlanningError
    from world_model.maps import GridMap

    occ = np.zeros((60, 60), dtype=bool)
    occ[:, 30] = True  # a wall with no way through: the planner must give up
    grid = GridMap((0.0, 0.0), 0.05, occ, np.zeros((60, 60), dtype=np.int16), ("room",))
    planner = OmplPlanner(grid, 0.1, plan_iterations=300)
    with pytest.raises(PlanningError, match="300 iterations"):
        planner.plan((0.5, 1.5), (2.5, 1.5))
    with pytest.raises(ValueError, match="plan_iterations"):
        OmplPlanner(grid, 0.1, plan_iterations=0)

"""The Gymnasium environment and the learned baselines' training (PPO, FFO)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim_backend
from robot_app.demo import demo_episode
from sim_backend.episode import Episode
from sim_backend.gym_env import ACTIONS, ENV_ID, REWARD_FOUND, HomeEmergencyEnv

HOMES = Path(sim_backend.__file__).parent / "homes"


def _env(**kw: object) -> HomeEmergencyEnv:
    return HomeEmergencyEnv([demo_episode(positive=True)], scene_dir=HOMES, **kw)  # type: ignore[arg-type]


def test_env_passes_gymnasiums_checker_and_is_registered() -> None:
    env = _env()
    check_env(env, skip_render_check=True)
    made = gymnasium.make(ENV_ID, episodes=[demo_episode()], scene_dir=HOMES)
    obs, info = made.reset(seed=3)
    assert made.observation_space.contains(obs)
    assert info["episode_id"] == "demo-fall"
    made.close()


def test_same_seed_same_observations_and_rewards() -> None:
    def run() -> list[float]:
        env = _env()
        env.reset(seed=5)
        env.action_space.seed(5)
        out = []
        for _ in range(40):
            obs, reward, term, trunc, _ = env.step(env.action_space.sample())
            out.append(float(reward) + float(obs["spectrogram"].sum()) * 1e-6)
            if term or trunc:
                break
        return out

    assert run() == run()


def _blocked_pose(env: HomeEmergencyEnv) -> tuple[float, float, float]:
    """From the start, drive west until the next forward move would hit something."""
    env.reset(seed=0)
    w = env.world
    assert w is not None
    x, y = w.x, w.y
    while w.grid.segment_clear((x, y), (x - 0.15, y), w.settings.robot_radius):
        x -= 0.15
    return (x, y, math.pi)


def _good_view_pose(ep: Episode) -> tuple[float, float, float]:
    """A free pose 1-2.5 m from the source, facing it, from which it is seen well."""
    from sim_backend.gym_env import good_view
    from sim_backend.scene import load_scene
    from sim_backend.world import SimWorld

    scene = load_scene(HOMES / ep.scene)
    sx, sy = ep.source.position
    for d in (1.2, 1.6, 2.0, 2.4):
        for k in range(24):
            a = 2 * math.pi * k / 24
            x, y = sx + d * math.cos(a), sy + d * math.sin(a)
            try:
                w = SimWorld(scene, replace(ep, start=(x, y, a + math.pi)))
            except ValueError:
                continue
            if good_view(w, 0.04, 3.0):
                return (x, y, a + math.pi)
    raise AssertionError("no good view of the demo source")


def test_refused_move_spends_the_step_and_good_view_terminates_with_the_bonus() -> None:
    ep = demo_episode(positive=True)
    env = HomeEmergencyEnv([replace(ep, start=_blocked_pose(_env()))], scene_dir=HOMES)
    env.reset(seed=0)
    _, reward, term, trunc, info = env.step(ACTIONS.index("forward"))
    assert info["collided"] and info["steps"] == 1 and info["collisions"] == 1
    assert reward == pytest.approx(-0.01) and not term and not trunc
    env = HomeEmergencyEnv([replace(ep, start=_good_view_pose(ep))], scene_dir=HOMES)
    env.reset(seed=0)
    _, reward, term, trunc, info = env.step(ACTIONS.index("listen"))
    assert term and not trunc and info["found"]
    assert float(reward) >= REWARD_FOUND - 0.01


def test_budget_truncates() -> None:
    env = _env(step_budget=3)
    env.reset(seed=0)
    flags = [env.step(ACTIONS.index("turn_left"))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_vectorised_envs_step_in_lockstep() -> None:
    envs = gymnasium.vector.SyncVectorEnv([lambda: _env(step_budget=5) for _ in range(2)])
    obs, _ = envs.reset(seed=[0, 1])
    assert obs["rgb"].shape == (2, 64, 64, 3)
    for _ in range(6):
        obs, reward, term, trunc, _ = envs.step(np.array([0, 2]))
    assert reward.shape == (2,)
    envs.close()


def test_short_ppo_training_writes_a_loadable_checkpoint_and_curves(tmp_path: Path) -> None:
    from sim_backend.learned.policy import load_policy
    from sim_backend.learned.ppo import PPOSettings, train

    s = PPOSettings(
        steps=128, envs=2, rollout=32, minibatches=1, homes=1, episodes=4, step_budget=40
    )
    path = train(tmp_path, s, progress=False)
    policy, meta = load_policy(path)
    assert meta["steps"] == 128
    assert (tmp_path / "ppo_curves.png").stat().st_size > 0
    assert "mean_return" in (tmp_path / "ppo_log.csv").read_text().splitlines()[0]
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a PPO checkpoint"):
        load_policy(tmp_path / "junk.pt")
    with pytest.raises(ValueError, match="train ppo"):
        load_policy(tmp_path / "missing.pt")
    assert policy.config["n_actions"] == len(ACTIONS)


def test_ffo_learns_from_held_out_homes_and_predicts_a_map_position(tmp_path: Path) -> None:
    from sim_backend.learned.ffo import FFOSettings, load_locator, predict, train

    path = train(
        tmp_path, FFOSettings(homes=2, episodes=6, poses_per_episode=4, epochs=3), progress=False
    )
    net, meta = load_locator(path)
    assert meta["samples"] == 24 and math.isfinite(meta["val_median_error_m"])
    rng = np.random.default_rng(0)
    x, y = predict(net, rng.normal(0, 0.01, (16000, 4)).astype(np.float32), (1.0, 2.0, 0.5))
    assert math.isfinite(x) and math.isfinite(y)
    assert (tmp_path / "ffo_curves.png").stat().st_size > 0


def test_bench_runs_ppo_and_ffo_from_trained_checkpoints(tmp_path: Path) -> None:
    import argparse
    import json

    from robot_app.config import load_config
    from sim_backend.bench import runner
    from sim_backend.learned.ffo import FFOSettings
    from sim_backend.learned.ffo import train as train_ffo
    from sim_backend.learned.ppo import PPOSettings
    from sim_backend.learned.ppo import train as train_ppo

    weights = tmp_path / "weights"
    train_ppo(
        weights,
        PPOSettings(steps=64, envs=2, rollout=32, minibatches=1, homes=1, episodes=2),
        progress=False,
    )
    train_ffo(weights, FFOSettings(homes=1, episodes=2, poses_per_episode=2, epochs=1), False)
    p = argparse.ArgumentParser()
    runner.add_arguments(p)
    out = tmp_path / "bench"
    argv = ["--generate", "2", "--out", str(out), "--agents", "ppo,ffo", "--workers", "1"]
    args = p.parse_args([*argv, "--learned-weights", str(weights)])
    assert runner.main(args, load_config(None)) == 0
    summary = json.loads((out / "results.json").read_text())
    assert summary["ppo"]["all"]["n"] == 2 and summary["ffo"]["all"]["n"] == 2
    assert not summary["_run"]["errors"]
    # A folder without checkpoints is an error row naming the training command, not a crash.
    args = p.parse_args(
        [*argv[:3], str(tmp_path / "b2"), *argv[4:], "--learned-weights", str(tmp_path)]
    )
    assert runner.main(args, load_config(None)) == 1
    errors = json.loads((tmp_path / "b2" / "results.json").read_text())["_run"]["errors"]
    assert errors and "train ppo" in " ".join(errors)

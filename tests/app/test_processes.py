"""Components in separate processes over loopback TCP, and a skill process dying mid-goal."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from behaviours.context import TreeContext
from interfaces.session import ZenohSettings
from robot_app.config import load_config
from robot_app.demo import demo_episode
from robot_app.launch import new_stack, start_backend, start_perception, start_world_model
from robot_app.runner import TreeRunner
from sim_backend.episode import save_episodes
from tests.conftest import EXAMPLE_HOME, free_port

CLI = [sys.executable, "-m", "robot_app.cli", "-v", "run", "--set", "robot.backend=sim"]


def _spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    fh = log.open("wb")
    return subprocess.Popen(CLI + args, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


@pytest.mark.slow
def test_positive_episode_across_processes(tmp_path: Path) -> None:
    episodes = tmp_path / "demo.jsonl"
    save_episodes([demo_episode(positive=True)], episodes)
    hub = f"tcp/127.0.0.1:{free_port()}"
    procs = [
        _spawn(
            [
                "--only",
                "backend",
                "--listen",
                hub,
                "--scene",
                str(EXAMPLE_HOME),
                "--episode",
                str(episodes),
            ],
            tmp_path / "backend.log",
        ),
        _spawn(["--only", "skills", "--connect", hub], tmp_path / "skills.log"),
        _spawn(
            ["--only", "world_model", "--connect", hub, "--scene", str(EXAMPLE_HOME)],
            tmp_path / "world.log",
        ),
        _spawn(["--only", "perception", "--connect", hub], tmp_path / "perception.log"),
    ]
    try:
        tree = subprocess.run(
            CLI
            + [
                "--only",
                "tree",
                "--connect",
                hub,
                "--json",
                "--max-wall-s",
                "120",
                "--set",
                "tree.setup_timeout_s=60",
            ],
            capture_output=True,
            text=True,
            timeout=180,
        )
        logs = {p.name: p.read_text(errors="replace")[-2000:] for p in tmp_path.glob("*.log")}
        assert tree.returncode == 0, (tree.stdout, tree.stderr, logs)
        outcome = json.loads(tree.stdout.strip().splitlines()[-1])
        assert outcome["outcome"] == "alert"
        assert outcome["alert_room"] == "office"
    finally:
        _stop(procs)


@pytest.mark.slow
def test_killed_skill_process_fails_the_tree_within_two_seconds(
    example_scene, tmp_path: Path
) -> None:
    cfg = load_config()
    hub = f"tcp/127.0.0.1:{free_port()}"
    stack = new_stack(ZenohSettings(listen=(hub,)))
    skills = _spawn(["--only", "skills", "--connect", hub], tmp_path / "skills.log")
    try:
        world = start_backend(stack, example_scene, demo_episode(positive=True))
        start_perception(stack, cfg)
        start_world_model(stack, cfg, example_scene)
        context = TreeContext(stack.session, stack.keys, cfg.tree)
        runner = TreeRunner(context)
        runner.setup()  # waits for the skills process's liveliness tokens
        killed_at: list[float] = []

        def kill_mid_goal() -> bool:
            # Kill the skills process while it drives: SIGKILL, no goodbye.
            if not killed_at and world.path_length > 0.5:
                os.killpg(skills.pid, signal.SIGKILL)
                killed_at.append(time.monotonic())
            return False

        outcome = runner.run(
            until=lambda r: r.outcome is not None, max_wall_s=60, stop=kill_mid_goal
        )
        noticed = time.monotonic() - killed_at[0]
        runner.shutdown()
        context.close()
        assert outcome is not None and outcome.outcome == "failed"
        assert "SERVER_DIED" in outcome.message or "SERVER_UNAVAILABLE" in outcome.message, (
            outcome.message
        )
        assert noticed < 2.0, f"took {noticed:.2f} s to notice"
    finally:
        _stop([skills])
        stack.close()

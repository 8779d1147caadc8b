"""Components in separate processes over loopback TCP, and the tree stopped and restarted.

Every process killed or hung, idle and mid-episode: ``tests/security/test_fault_matrix.py``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from interfaces.messages import Outcome, decode
from interfaces.session import ZenohSettings, payload_bytes
from robot_app.config import load_config
from robot_app.demo import demo_episode
from robot_app.launch import (
    new_stack,
    start_backend,
    start_perception,
    start_skills,
    start_world_model,
)
from sim_backend.episode import save_episodes
from sim_backend.scene import Scene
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
def test_tree_process_stop_cancels_its_goal_and_a_restart_resumes_the_incident(
    example_scene: Scene, tmp_path: Path
) -> None:
    cfg = load_config()
    hub = f"tcp/127.0.0.1:{free_port()}"
    stack = new_stack(ZenohSettings(listen=(hub,)))
    s, k = stack.session, stack.keys
    outcomes: list[Outcome] = []
    sub = s.declare_subscriber(
        k.outcome, lambda m: outcomes.append(decode(Outcome, payload_bytes(m)))
    )
    state = tmp_path / "state"
    tree_args = ["--only", "tree", "--service", "--connect", hub]
    tree_args += ["--set", f"robot.state_dir={state}", "--set", "tree.setup_timeout_s=60"]

    def tree_alive() -> bool:
        return any(r.ok is not None for r in s.liveliness().get(k.alive("tree"), timeout=1.0))

    def wait(what: str, cond: Callable[[], bool], timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while not cond():
            assert time.monotonic() < end, f"{what} not within {timeout_s} s"
            time.sleep(0.02)

    tree = None
    try:
        world = start_backend(stack, example_scene, demo_episode(positive=True))
        start_skills(stack, cfg)
        start_perception(stack, cfg)
        start_world_model(stack, cfg, example_scene)
        tree = _spawn(tree_args, tmp_path / "tree1.log")
        wait("the tree's liveliness token", tree_alive, 60)
        wait("driving", lambda: world.path_length > 0.5, 60)
        os.killpg(tree.pid, signal.SIGTERM)
        tree.wait(timeout=20)
        stopped_at = world.steps
        wait("the token gone", lambda: not tree_alive(), 2)
        time.sleep(0.5)  # a navigate goal still running would drive on meanwhile
        assert world.steps - stopped_at <= 1, "the navigate goal kept driving"
        assert (state / "incident.json").exists() and not outcomes

        tree = _spawn(tree_args, tmp_path / "tree2.log")
        wait("the resumed incident's outcome", lambda: bool(outcomes), 90)
        assert outcomes[0].outcome == "alert" and outcomes[0].alert_room == "office"
        assert "resuming the incident" in (tmp_path / "tree2.log").read_text()

        os.killpg(tree.pid, signal.SIGKILL)  # no goodbye: its token still goes
        t0 = time.monotonic()
        wait("the killed tree's token gone", lambda: not tree_alive(), 2)
        assert time.monotonic() - t0 < 2.0
    finally:
        if tree is not None:
            _stop([tree])
        sub.undeclare()  # type: ignore[no-untyped-call]
        stack.close()

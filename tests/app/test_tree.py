"""The tree: it renders with no middleware, and reacts to a deaf microphone."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import threading
import time
from pathlib import Path

import py_trees
import zenoh

from behaviours.context import TreeContext
from behaviours.settings import TreeSettings
from behaviours.tree import create_root
from interfaces.messages import Health, decode
from interfaces.session import JSON, payload_bytes
from robot_app.config import load_config
from robot_app.demo import demo_episode
from robot_app.launch import (
    new_stack,
    start_backend,
    start_perception,
    start_skills,
    start_world_model,
)
from robot_app.runner import TreeRunner
from sim_backend.episode import AudioSpec
from sim_backend.scene import Scene


def test_tree_renders_without_zenoh() -> None:
    root = create_root(TreeSettings())
    text = py_trees.display.unicode_tree(root)
    for name in (
        "Gather",
        "Respond",
        "Search next room",
        "Back off and replan",
        "Scan around",
        "Confirm candidate",
        "Listen for trouble",
    ):
        assert name in text
    dot = py_trees.display.dot_tree(root).to_string()
    assert "Skip unreachable room" in dot


def test_tree_command_writes_dot(tmp_path: Path) -> None:
    out = tmp_path / "tree.dot"
    proc = subprocess.run(
        [sys.executable, "-m", "robot_app.cli", "tree", "--dot", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Respond" in proc.stdout and out.read_text().startswith("digraph")


def test_deaf_microphone_is_reported_and_recovery_noticed(example_scene: Scene) -> None:
    cfg = load_config()
    stack = new_stack()
    s, k = stack.session, stack.keys
    seen: list[Health] = []
    lock = threading.Lock()

    def on_health(sample: zenoh.Sample) -> None:
        with lock:
            seen.append(decode(Health, payload_bytes(sample)))

    sub = s.declare_subscriber(k.health("tree"), on_health)
    try:
        quiet = dataclasses.replace(demo_episode(positive=False), audio=AudioSpec(sound="silence"))
        start_backend(stack, example_scene, quiet)
        start_skills(stack, cfg)
        start_perception(stack, cfg)
        start_world_model(stack, cfg, example_scene)
        runner = TreeRunner(TreeContext(s, k, cfg.tree))
        runner.setup()
        s.put(
            k.health("microphone"),
            Health(
                component="microphone", state="deaf", t=time.time(), message="device vanished"
            ).encode(),
            encoding=JSON,
        )

        def wait_for(state: str) -> Health:
            end = time.monotonic() + 10
            while time.monotonic() < end:
                runner.tick()
                with lock:
                    match = [h for h in seen if h.state == state]
                if match:
                    return match[-1]
                time.sleep(0.01)
            raise AssertionError(f"no health/tree {state!r} in time; saw {seen}")

        degraded = wait_for("degraded")
        assert "microphone deaf (device vanished)" in degraded.message
        s.put(
            k.health("microphone"),
            Health(component="microphone", state="ok", t=time.time()).encode(),
            encoding=JSON,
        )
        assert wait_for("ok").message == "hearing again"
        runner.shutdown()
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]
        stack.close()

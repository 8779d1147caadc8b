"""A dead camera, base or VLM is reported, but only a deaf microphone stops the listening."""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Literal

import zenoh

from behaviours.context import TreeContext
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


def test_only_hearing_makes_the_tree_deaf(example_scene: Scene) -> None:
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
        broken: tuple[tuple[str, Literal["dead", "degraded"]], ...] = (
            ("camera", "dead"),
            ("base", "dead"),
            ("vlm", "degraded"),
        )
        for component, state in broken:
            s.put(
                k.health(component),
                Health(component=component, state=state, t=time.time(), message="gone").encode(),
                encoding=JSON,
            )

        def deaf_within(seconds: float) -> bool:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                runner.tick()
                with lock:
                    if any(h.state == "degraded" for h in seen):
                        return True
                time.sleep(0.01)
            return False

        assert not deaf_within(1.0), seen
        s.put(
            k.health("microphone"),
            Health(
                component="microphone", state="dead", t=time.time(), message="unplugged"
            ).encode(),
            encoding=JSON,
        )
        assert deaf_within(10.0)
        runner.shutdown()
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]
        stack.close()

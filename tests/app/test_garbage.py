"""Malformed messages from any peer are dropped; nothing crashes, the job still gets done."""

from __future__ import annotations

from behaviours.context import TreeContext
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

SKILLS = ("listen", "navigate", "scan", "verify", "alert")

GARBAGE = [
    b"",
    b"\x00\xff\xfe",
    b"not json",
    b"[1,2,3]",
    b'{"schema": "skill_goal/9"}',
    b'{"schema": "pose/1", "x": "NaN"}',
    b"{" * 1000,
]


def test_garbage_on_every_key_is_dropped(example_scene) -> None:
    cfg = load_config()
    stack = new_stack()
    s = stack.session
    k = stack.keys
    try:
        start_backend(stack, example_scene, demo_episode(positive=True))
        start_skills(stack, cfg)
        listen = start_perception(stack, cfg)
        service = start_world_model(stack, cfg, example_scene)
        context = TreeContext(s, k, cfg.tree)
        runner = TreeRunner(context)
        runner.setup()
        put_keys = [
            k.audio,
            k.pose,
            k.audio_event,
            k.world_posterior,
            k.world_observation,
            k.alert_ack,
            k.alert,
        ]
        for skill in SKILLS:
            put_keys += [k.skill_cancel(skill), k.skill_result(skill), k.skill_feedback(skill)]
        query_keys = [k.world_query, k.backend_step, *[k.skill_goal(x) for x in SKILLS]]
        for payload in GARBAGE:
            for key in put_keys:
                s.put(key, payload, attachment=payload or None)
            for key in query_keys:
                replies = list(s.get(key, payload=payload, timeout=2.0))
                # Every queryable answers at once (an error or a rejection): none goes silent.
                assert (
                    len(replies) == 1 and replies[0].ok is not None or replies[0].err is not None
                ), key
        assert listen.dropped.dropped >= len(GARBAGE) - 1
        assert service.dropped.dropped >= len(GARBAGE)
        outcome = runner.run_incident(max_wall_s=60)
        runner.shutdown()
        context.close()
        assert outcome is not None and outcome.outcome == "alert" and outcome.alert_room == "office"
    finally:
        stack.close()

"""The tree answering simulated emergencies over real Zenoh, every component in one process."""

from __future__ import annotations

import dataclasses
import threading

import zenoh

from interfaces.keys import Keys
from interfaces.messages import Alert, decode
from interfaces.session import payload_bytes
from robot_app.config import load_config
from robot_app.demo import demo_episode
from robot_app.launch import run_episode
from sim_backend.scene import Scene
from sim_backend.world import SimSettings


def test_fallen_person_raises_an_alert_in_the_right_room(
    example_scene: Scene, session: zenoh.Session
) -> None:
    alerts: list[Alert] = []
    got = threading.Event()

    def on_alert(sample: zenoh.Sample) -> None:
        alerts.append(decode(Alert, payload_bytes(sample)))
        got.set()

    sub = session.declare_subscriber(Keys().alert, on_alert)
    run = run_episode(example_scene, demo_episode(positive=True), load_config(), session=session)
    # The subscriber's callback runs on a Zenoh thread: wait for it before undeclaring.
    got.wait(5.0)
    sub.undeclare()  # type: ignore[no-untyped-call]
    assert run.outcome is not None and run.outcome.outcome == "alert"
    assert run.outcome.alert_room == "office" == run.world.episode.source.room
    assert run.world.collisions == 0
    assert run.world.seen_step is not None  # it really saw the person
    assert got.is_set() and alerts[0].room == "office" and alerts[0].emergency_class == "fall"
    assert alerts[0].image_jpeg_b64, "the alert carries the image that was verified"


def test_fallen_box_clears_every_room_without_an_alert(example_scene: Scene) -> None:
    episode = dataclasses.replace(demo_episode(positive=False), step_budget=2500)
    # The exact pseudo-truth: with the benchmark's default SRP-PHAT-sized direction
    # error the tree does not clear this home in 2500 steps (a known gap, measured).
    run = run_episode(example_scene, episode, load_config(), sim=SimSettings(direction="exact"))
    assert run.outcome is not None
    assert run.outcome.outcome == "all_clear", run.outcome
    assert sorted(run.outcome.rooms_checked) == sorted(example_scene.room_ids)
    assert run.world.collisions == 0


def test_same_seed_gives_the_same_trajectory(example_scene: Scene) -> None:
    cfg = load_config()
    a = run_episode(example_scene, demo_episode(positive=True), cfg)
    b = run_episode(example_scene, demo_episode(positive=True), cfg)
    assert a.world.actions == b.world.actions
    assert a.world.trajectory == b.world.trajectory


def test_clearing_a_house_is_the_same_every_time(example_scene: Scene) -> None:
    # Many arrivals and scans: a look started and then cut short at a moment set by
    # thread timing would change the step count or the verifier's draws between runs.
    cfg = load_config()
    episode = dataclasses.replace(demo_episode(positive=False), step_budget=2500)
    runs = [run_episode(example_scene, episode, cfg) for _ in range(3)]
    assert len({tuple(r.world.actions) for r in runs}) == 1
    assert len({r.world.verify_calls for r in runs}) == 1

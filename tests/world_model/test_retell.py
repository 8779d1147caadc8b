"""A world model started again mid-incident, told the incident by the tree's reset,
answers as the one that heard it all."""

from __future__ import annotations

import time

import pytest

from interfaces.messages import AudioEvent, EmergencyClass, Observation, Pose, WorldRequest
from robot_app.config import load_config
from robot_app.demo import demo_episode
from robot_app.launch import new_stack, start_backend, start_world_model
from sim_backend.scene import Scene

# Heard from the living room, from the direction of the office.
FALL = AudioEvent(
    label="Thump, thud",
    score=0.9,
    emergency_class=EmergencyClass.FALL,
    t=1.0,
    window_start=-3.0,
    direction=0.18,
    direction_sigma=0.3,
    robot_pose=Pose(x=1.5, y=1.5, yaw=0.0),
    seq=3,
    epoch="e1",
)


def test_a_restarted_world_model_told_the_incident_answers_as_one_that_heard_it(
    example_scene: Scene,
) -> None:
    cfg = load_config()
    checked = Observation(kind="room_checked", room="living_room", t=time.time())
    reset = WorldRequest(op="reset", audio_seq=FALL.seq, audio_epoch=FALL.epoch)
    stacks = [new_stack(), new_stack()]  # two embedded sessions: two world models apart
    try:
        models = []
        for stack in stacks:
            start_backend(stack, example_scene, demo_episode(positive=True))
            models.append(start_world_model(stack, cfg, example_scene))
        heard, restarted = models
        prior = restarted.handle(reset)  # it never heard the sound

        # The first heard the fall from perception, the incident opened, a room was checked.
        stacks[0].session.put(stacks[0].keys.audio_event, FALL.encode())
        heard.handle(reset)
        expected = heard.handle(WorldRequest(op="observe", observation=checked))

        told = restarted.handle(
            reset.model_copy(update={"sounds": [FALL], "observations": [checked]})
        )
        assert told.checked == expected.checked == ["living_room"]
        assert told.best == expected.best
        assert told.rooms == pytest.approx(expected.rooms)
        assert told.rooms != pytest.approx(prior.rooms)  # the sound counts
        # Told what it heard (the tree restarted, not the world model): the sound counts once.
        again = heard.handle(reset.model_copy(update={"sounds": [FALL]}))
        assert again.rooms == pytest.approx(heard.handle(reset).rooms)
    finally:
        for stack in stacks:
            stack.close()

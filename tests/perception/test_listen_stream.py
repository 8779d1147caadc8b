"""The listen skill in stream mode (the robot): no sound is lost between two listens.

The tree listens in goals of about a second, with a tick between them, and not at
all while it drives, looks or turns; the microphone's windows complete whenever
they do. A fall is one event (the trigger rules debounce it), so an event that
completes while no goal waits must still reach the next listen.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
import zenoh
from numpy.typing import NDArray

from interfaces.action import ActionClient, ActionServer
from interfaces.keys import Keys
from interfaces.messages import (
    LISTEN,
    AudioEvent,
    AudioFrameHeader,
    ListenGoal,
    ListenResult,
    decode,
    encode_audio,
    new_epoch,
)
from interfaces.session import payload_bytes
from perception.classifier import ClassifierSettings, load_classifier
from perception.listen import AudioPipeline, DirectionSettings, ListenSkill
from perception.triggers import TriggerRules, TriggerSettings
from sim_backend.bench.latency import render_timeline, wait_for
from sim_backend.scene import Scene

RATE = 16000
BLOCK = 1024  # 64 ms, the microphone's block
ROBOT = (2.0, 2.5, 0.4)  # living room


@dataclass
class Listening:
    session: zenoh.Session
    keys: Keys
    client: ActionClient[ListenGoal, ListenResult]
    heard: list[AudioEvent]

    def listen(self, wait_s: float) -> AudioEvent | None:
        result = self.client.wait(self.client.send(ListenGoal(wait_s=wait_s), 10.0))
        assert result.status == "succeeded" and result.data is not None, result
        return result.data.event

    def play(self, pcm: NDArray[np.float32]) -> None:
        """The microphone's frames for ``pcm``, as fast as they go (windows follow their stamps)."""
        pub = self.session.declare_publisher(self.keys.audio)
        epoch, t0 = new_epoch(), 1.8e9
        for seq, start in enumerate(range(0, pcm.shape[0], BLOCK)):
            block = np.ascontiguousarray(pcm[start : start + BLOCK], dtype=np.float32)
            header = AudioFrameHeader(
                rate=RATE,
                channels=block.shape[1],
                dtype="float32",
                t_start=t0 + start / RATE,
                seq=seq,
                epoch=epoch,
                source="mic",
            )
            payload, attachment = encode_audio(block, header)
            pub.put(payload, attachment=attachment)
        pub.undeclare()  # type: ignore[no-untyped-call]


@pytest.fixture
def listening(session: zenoh.Session) -> Iterator[Listening]:
    keys = Keys(robot_id="listen-stream")
    pipeline = AudioPipeline(
        load_classifier(ClassifierSettings()),
        TriggerRules(TriggerSettings()),
        DirectionSettings(method="none"),
    )
    skill = ListenSkill(session, keys, pipeline, None, mode="stream")
    server = ActionServer(session, keys, LISTEN, skill.execute)
    client = ActionClient(session, keys, LISTEN)
    heard: list[AudioEvent] = []
    sub = session.declare_subscriber(
        keys.audio_event, lambda s: heard.append(decode(AudioEvent, payload_bytes(s)))
    )
    try:
        assert client.wait_for_server(5.0)
        yield Listening(session, keys, client, heard)
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]
        server.close()
        skill.close()


def test_a_fall_heard_while_no_listen_goal_runs_reaches_the_next_listen(
    listening: Listening, example_scene: Scene
) -> None:
    # Nothing heard yet: a listen waits out its time and hears nothing.
    assert listening.listen(wait_s=0.2) is None
    pcm, _ = render_timeline(
        example_scene, ROBOT, [("person_fall", (3.5, 1.0), 1.5)], 7.0, np.random.default_rng(3)
    )
    # The fall while the tree is between listens (or driving): no goal is in flight.
    listening.play(pcm)
    assert wait_for(lambda: len(listening.heard) > 0, 10.0), "perception heard no fall"
    assert [e.emergency_class for e in listening.heard] == ["fall"]  # one fall, one event
    # The next listen gets it without waiting for another sound.
    assert listening.listen(wait_s=0.0) == listening.heard[0]
    # Taken once: the listen after that hears nothing new.
    assert listening.listen(wait_s=0.2) is None

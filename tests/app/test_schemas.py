"""Payloads: versioned JSON a plain client can read; malformed ones are named and dropped."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from interfaces.keys import Keys
from interfaces.messages import (
    AudioEvent,
    AudioFrameHeader,
    Pose,
    SchemaError,
    StepReply,
    decode,
    decode_audio,
    encode_audio,
)


def test_nested_messages_round_trip_and_are_plain_json() -> None:
    pose = Pose(x=1.0, y=2.0, yaw=0.5, t=3.0, step=7)
    reply = StepReply(pose=pose, collided=False, steps_used=7, budget=500)
    raw = reply.encode()
    doc = json.loads(raw)  # what any Zenoh client with the standard library sees
    assert doc["schema"] == "step_reply/1" and doc["pose"]["schema"] == "pose/1"
    assert decode(StepReply, raw) == reply


@pytest.mark.parametrize(
    ("payload", "expected"),
    [
        (b"\xff\xfe", "not JSON"),
        (b"[1, 2]", "expected a JSON object"),
        (b'{"schema": "audio_event/2"}', "schema version 'audio_event/2' is not supported"),
        (b'{"schema": "pose/1", "x": 1}', "expected schema 'audio_event/1', got 'pose/1'"),
        (
            b'{"schema": "audio_event/1", "label": "Thunk", "score": "high",'
            b' "emergency_class": "fall", "t": 1, "window_start": 0}',
            "audio_event/1: score: Input should be a valid number (got 'high')",
        ),
        (
            b'{"schema": "audio_event/1", "label": "Thunk", "score": 0.9,'
            b' "emergency_class": "fall", "t": 1}',
            "audio_event/1: window_start: required key missing",
        ),
        (
            b'{"schema": "audio_event/1", "label": "Thunk", "score": 0.9,'
            b' "emergency_class": "flood", "t": 1, "window_start": 0}',
            "audio_event/1: emergency_class: Input should be 'fall', 'fire', 'distress' or 'other'",
        ),
    ],
)
def test_malformed_events_name_the_field(payload: bytes, expected: str) -> None:
    with pytest.raises(SchemaError, match=re.escape(expected)):
        decode(AudioEvent, payload)


def test_audio_frames_are_raw_pcm_with_a_json_header() -> None:
    x = np.linspace(-0.5, 0.5, 800, dtype=np.float32).reshape(200, 4)
    header = AudioFrameHeader(
        rate=16000, channels=4, dtype="int16", t_start=1.5, seq=3, source="mic"
    )
    payload, att = encode_audio(x, header)
    assert len(payload) == 200 * 4 * 2 and json.loads(att)["schema"] == "audio_frame/1"
    y, h = decode_audio(payload, att)
    assert h.rate == 16000 and y.shape == (200, 4)
    assert np.allclose(x, y, atol=1e-4)
    with pytest.raises(SchemaError, match="not whole frames"):
        decode_audio(payload[:-2], att)
    with pytest.raises(SchemaError, match="missing attachment"):
        decode_audio(payload, None)


def test_keys_are_namespaced_and_checked() -> None:
    k = Keys("kitchen-bot", "acme/homes")
    assert k.skill_goal("navigate") == "acme/homes/kitchen-bot/skill/navigate/goal"
    assert k.alert_ack == "acme/homes/kitchen-bot/alert/ack"
    with pytest.raises(ValueError, match="robot_id"):
        Keys("bad id/with slash")

"""Payloads: versioned JSON a plain client can read; malformed ones are named and dropped."""

from __future__ import annotations

import json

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
    reply = StepReply(Pose(1.0, 2.0, 0.5, 3.0, 7), collided=False, steps_used=7, budget=500)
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
        (b'{"schema": "pose/1", "x": 1}', "audio_event/1"),
        (
            b'{"schema": "audio_event/1", "label": "Thunk", "score": "high",'
            b' "emergency_class": "falls", "t": 1, "window_start": 0}',
            "audio_event/1.score: expected a finite number",
        ),
        (
            b'{"schema": "audio_event/1", "label": "Thunk", "score": 0.9,'
            b' "emergency_class": "falls", "t": 1}',
            "audio_event/1.window_start: missing",
        ),
    ],
)
def test_malformed_events_name_the_field(payload: bytes, expected: str) -> None:
    with pytest.raises(SchemaError, match=expected.replace("(", r"\(")):
        decode(AudioEvent, payload)


def test_audio_frames_are_raw_pcm_with_a_json_header() -> None:
    x = np.linspace(-0.5, 0.5, 800, dtype=np.float32).reshape(200, 4)
    header = AudioFrameHeader(16000, 4, "int16", 1.5, 3, "mic")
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

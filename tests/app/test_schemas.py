"""Payloads: versioned JSON a plain client can read; malformed ones are named and dropped."""

from __future__ import annotations

import json
import math
import random
import re
from pathlib import Path

import numpy as np
import pytest

from interfaces.keys import Keys
from interfaces.messages import (
    AlertGoal,
    AudioEvent,
    AudioFrameHeader,
    Health,
    Message,
    NavigateGoal,
    Pose,
    SchemaError,
    StepReply,
    WorldRequest,
    decode,
    decode_audio,
    encode_audio,
    goal_type,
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


def test_committed_json_schemas_are_up_to_date() -> None:
    """docs/schemas is what the message models say (regenerate: home-emergency schemas)."""
    from interfaces import schemas

    out = Path(__file__).resolve().parents[2] / "docs" / "schemas"
    assert schemas.stale(out) == [], "run: home-emergency schemas --out docs/schemas"


def _finite(doc: object) -> bool:
    """Whether every number in ``doc`` is a finite double."""
    if isinstance(doc, dict):
        return all(_finite(v) for v in doc.values())
    if isinstance(doc, list):
        return all(_finite(v) for v in doc)
    if isinstance(doc, float):
        return math.isfinite(doc)
    if isinstance(doc, int) and not isinstance(doc, bool):
        return abs(doc) < 1e300
    return True


def test_a_standard_validator_agrees_with_the_decoder() -> None:
    """A third party validating with the published schemas accepts and refuses what we do."""
    jsonschema = pytest.importorskip("jsonschema")
    from interfaces import schemas

    docs = {name: json.loads(text) for name, text in schemas.documents().items()}
    keys = Keys()
    from tests.app.test_garbage import examples, mutate

    by_key = {
        keys.pose: "pose-v1.json",
        keys.audio_event: "audio_event-v1.json",
        keys.world_query: "world_request-v1.json",
        keys.skill_goal("navigate"): "skill_goal-v1-navigate.json",
        keys.skill_goal("alert"): "skill_goal-v1-alert.json",
        keys.health("microphone"): "health-v1.json",
    }
    types: dict[str, type[Message]] = {
        "pose-v1.json": Pose,
        "audio_event-v1.json": AudioEvent,
        "world_request-v1.json": WorldRequest,
        "skill_goal-v1-navigate.json": goal_type(NavigateGoal),
        "skill_goal-v1-alert.json": goal_type(AlertGoal),
        "health-v1.json": Health,
    }
    rng = random.Random(3)
    agreed = 0
    for key, name in by_key.items():
        valid = examples(keys)[key]
        validator = jsonschema.Draft202012Validator(docs[name])
        assert validator.is_valid(json.loads(valid)), name
        for _ in range(60):
            payload = mutate(valid, rng)
            try:
                doc = json.loads(payload)
            except (ValueError, RecursionError):
                continue  # not JSON (or too deep to parse): nothing for a schema to judge
            try:
                decode(types[name], payload)
                ours = True
            except SchemaError:
                ours = False
            if not _finite(doc):
                continue  # NaN, ±inf, 1e400: no JSON Schema keyword says "finite"
            assert validator.is_valid(doc) == ours, (name, payload[:200])
            agreed += 1
    assert agreed > 100

"""Malformed messages from any peer are dropped or answered with an error; nothing crashes.

A second Zenoh session on 127.0.0.1 plays an outside peer that knows the key space but
holds no project object: it sends raw bytes only. Seeded fuzzing mutates valid payloads
of every type (truncated, bytes flipped, fields replaced by absurd values, deep nesting,
huge numbers, NaN) and sends them to every key the sim composition subscribes to and to
every queryable that reads its payload; every query must be answered, memory must stay
bounded, and the next episode must still be handled correctly.
"""

from __future__ import annotations

import json
import logging
import random
import resource
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
import zenoh

from behaviours.context import TreeContext
from interfaces.keys import Keys
from interfaces.messages import (
    SKILLS,
    AlertAck,
    AudioEvent,
    AudioFrameHeader,
    EmergencyClass,
    ErrorCode,
    Health,
    Message,
    NavigateGoal,
    Observation,
    Pose,
    Posterior,
    SchemaError,
    SkillAck,
    SkillCancel,
    StepRequest,
    WorldRequest,
    decode,
    decode_audio,
    encode_audio,
    feedback_type,
    goal_type,
    result_type,
)
from interfaces.session import DropCounter, ZenohSettings, open_session, payload_bytes
from robot_app.config import load_config
from robot_app.demo import demo_episode
from robot_app.launch import (
    Stack,
    new_stack,
    start_backend,
    start_perception,
    start_skills,
    start_world_model,
)
from robot_app.runner import TreeRunner
from sim_backend.scene import Scene
from tests.conftest import free_port

TREE_SKILLS = ("listen", "navigate", "scan", "verify", "alert")

GARBAGE = [
    b"",
    b"\x00\xff\xfe",
    b"not json",
    b"[1,2,3]",
    b'{"schema": "skill_goal/9"}',
    b'{"schema": "pose/1", "x": "NaN"}',
    b"{" * 1000,
]


@dataclass
class Composition:
    """The sim composition listening on loopback, and an outside peer connected to it."""

    stack: Stack
    context: TreeContext
    runner: TreeRunner
    peer: zenoh.Session

    @property
    def keys(self) -> Keys:
        return self.stack.keys

    def counters(self) -> list[DropCounter]:
        parts: list[Any] = [*self.stack.parts, *self.context._clients.values()]
        parts += list(self.runner.root.iterate())
        return [p.dropped for p in parts if isinstance(getattr(p, "dropped", None), DropCounter)]

    def dropped(self) -> int:
        return sum(c.dropped for c in self.counters())

    def wait_dropped(self, at_least: int, timeout_s: float = 30.0) -> int:
        end = time.monotonic() + timeout_s
        while self.dropped() < at_least and time.monotonic() < end:
            time.sleep(0.01)
        return self.dropped()

    def query(self, key: str, payload: bytes) -> list[zenoh.Reply]:
        return list(self.peer.get(key, payload=payload, timeout=5.0))

    def incident_outcome(self) -> tuple[str, str | None]:
        outcome = self.runner.run_incident(max_wall_s=60)
        assert outcome is not None
        return outcome.outcome, outcome.alert_room


@pytest.fixture
def composition(example_scene: Scene) -> Iterator[Composition]:
    cfg = load_config()
    hub = f"tcp/127.0.0.1:{free_port()}"
    stack = new_stack(ZenohSettings(listen=(hub,)))
    peer = open_session(ZenohSettings(mode="client", connect=(hub,)))
    try:
        start_backend(stack, example_scene, demo_episode(positive=True))
        start_skills(stack, cfg)
        start_perception(stack, cfg)
        start_world_model(stack, cfg, example_scene)
        context = TreeContext(stack.session, stack.keys, cfg.tree)
        runner = TreeRunner(context)
        runner.setup()
        yield Composition(stack, context, runner, peer)
        runner.shutdown()
        context.close()
    finally:
        peer.close()  # type: ignore[no-untyped-call]
        stack.close()


# --- what the composition reads, and a valid example of each -------------------------------


def _pose() -> Pose:
    return Pose(x=1.0, y=2.0, yaw=0.3, t=5.0, step=3)


def _event() -> AudioEvent:
    return AudioEvent(
        label="Thunk",
        score=0.9,
        emergency_class=EmergencyClass.FALL,
        t=4.0,
        window_start=0.0,
        direction=0.4,
        direction_sigma=0.2,
        robot_pose=_pose(),
        labels=[("Thunk", 0.9)],
        seq=9,
    )


def _decoder(cls: type[Message]) -> Callable[[bytes], object]:
    return lambda payload: decode(cls, payload)


def subscribed(keys: Keys) -> dict[str, Callable[[bytes], object]]:
    """Every key the sim composition subscribes to, with the decoder that guards it."""
    out = {
        keys.pose: _decoder(Pose),
        keys.audio_event: _decoder(AudioEvent),
        keys.world_posterior: _decoder(Posterior),
        keys.world_observation: _decoder(Observation),
        keys.alert_ack: _decoder(AlertAck),
        keys.health("microphone"): _decoder(Health),
    }
    for name, spec in SKILLS.items():
        out[keys.skill_cancel(name)] = _decoder(SkillCancel)
        if name in TREE_SKILLS:
            out[keys.skill_result(name)] = _decoder(result_type(spec.result))
            if spec.feedback is not None:
                out[keys.skill_feedback(name)] = _decoder(feedback_type(spec.feedback))
    return out


def queryables(keys: Keys) -> dict[str, Callable[[bytes], object]]:
    """Every queryable that reads its payload (info, pose, capture and the verifier ignore it)."""
    out = {keys.world_query: _decoder(WorldRequest), keys.backend_step: _decoder(StepRequest)}
    for name, spec in SKILLS.items():
        out[keys.skill_goal(name)] = _decoder(goal_type(spec.goal))
    return out


def examples(keys: Keys) -> dict[str, bytes]:
    """A valid payload for each fuzzed key: the seeds of the mutations."""
    posterior = Posterior(
        rooms={"office": 0.6, "kitchen": 0.4}, checked=[], unreachable=[], best="office", t=1.0
    )
    obs = Observation(kind="room_checked", room="office", t=1.0, coverage=0.5)
    goals: dict[str, Message] = {
        "listen": SKILLS["listen"].goal(),
        "navigate": NavigateGoal(target=(1.0, 2.0), max_steps=5),
        "scan": SKILLS["scan"].goal(),
        "verify": SKILLS["verify"].goal(context="scan"),
        "alert": SKILLS["alert"].goal(
            emergency_class=EmergencyClass.FALL, room="office", position=(1.0, 2.0)
        ),
        "explore": SKILLS["explore"].goal(rooms=["office"]),
    }
    out = {
        keys.pose: _pose().encode(),
        keys.audio_event: _event().encode(),
        keys.world_posterior: posterior.encode(),
        keys.world_observation: obs.encode(),
        keys.alert_ack: AlertAck(alert_id="a1", by="m").encode(),
        keys.health("microphone"): Health(component="microphone", state="ok", t=1.0).encode(),
        keys.world_query: WorldRequest(op="observe", observation=obs, robot=(1.0, 1.0)).encode(),
        keys.backend_step: StepRequest(action="forward").encode(),
    }
    for name, spec in SKILLS.items():
        out[keys.skill_cancel(name)] = SkillCancel(goal_id="g1").encode()
        out[keys.skill_goal(name)] = goal_type(spec.goal)(
            goal_id="g1", skill=name, deadline=time.time() + 60, params=goals[name]
        ).encode()
        out[keys.skill_result(name)] = (
            b'{"schema":"skill_result/1","goal_id":"g1","status":"failed","code":"INTERNAL"}'
        )
        out[keys.skill_feedback(name)] = (
            b'{"schema":"skill_feedback/1","goal_id":"g1","data":{"schema":"navigate_feedback/1",'
            b'"steps":1,"x":0,"y":0,"yaw":0}}'
        )
    return out


# --- mutations ----------------------------------------------------------------------------

_RAW = "\x00raw{}\x00"  # a placeholder swapped for raw JSON text after dumping

NASTY: list[Any] = [
    None,
    True,
    "",
    -1,
    0,
    2**62,
    2**70,
    1e308,
    "x" * 5000,
    "line\nCRITICAL forged",
    [],
    {},
    [[[[[]]]]],
    {"schema": "pose/1"},
    ("raw", "NaN"),
    ("raw", "Infinity"),
    ("raw", "-Infinity"),
    ("raw", "9" * 401),
    ("raw", "9" * 5001),
    ("raw", "1e400"),
    ("raw", "[" * 3000 + "]" * 3000),
    ("raw", '{"a":' * 3000 + "1" + "}" * 3000),
]


def _dump(doc: Any) -> bytes:
    raws: list[str] = []

    def prepare(v: Any) -> Any:
        if isinstance(v, tuple) and len(v) == 2 and v[0] == "raw":
            raws.append(v[1])
            return _RAW.format(len(raws) - 1)
        if isinstance(v, dict):
            return {k: prepare(x) for k, x in v.items()}
        if isinstance(v, list):
            return [prepare(x) for x in v]
        return v

    text = json.dumps(prepare(doc))
    for i, raw in enumerate(raws):
        text = text.replace(json.dumps(_RAW.format(i)), raw)
    return text.encode()


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


def _replace(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(doc, dict):
        return {**doc, head: _replace(doc[head], rest, value)}
    copy = list(doc)
    copy[head] = _replace(copy[head], rest, value)
    return copy


def mutate(valid: bytes, rng: random.Random) -> bytes:
    """One malformed variant of ``valid``."""
    kind = rng.randrange(7)
    if kind == 0:
        return rng.randbytes(rng.randrange(0, 300))
    if kind == 1:
        return valid[: rng.randrange(0, max(1, len(valid)))]
    if kind == 2:
        data = bytearray(valid)
        for _ in range(rng.randrange(1, 6)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        return bytes(data)
    doc = json.loads(valid)
    path = rng.choice(_paths(doc))
    if kind == 3 and path:
        # Drop a key (a required field goes missing) or null a list item.
        parent = doc
        for p in path[:-1]:
            parent = parent[p]
        if isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent[path[-1]] = None
        return _dump(doc)
    if kind == 4 and isinstance(doc, dict):
        doc[rng.choice(["extra", "schema_", "__class__", "x" * 300])] = rng.choice(NASTY)
        return _dump(doc)
    return _dump(_replace(doc, path, rng.choice(NASTY)))


def fuzz_payloads(keys: Keys, n: int, seed: int) -> Iterator[tuple[str, bytes, bytes | None, bool]]:
    """(key, payload, attachment, is_query): malformed payloads only, seeded."""
    rng = random.Random(seed)
    subs, queries, seeds = subscribed(keys), queryables(keys), examples(keys)
    header = AudioFrameHeader(
        rate=16000, channels=1, dtype="int16", t_start=0.0, seq=1, source="fuzz"
    )
    pcm, att = encode_audio(np.zeros((160, 1), dtype=np.float32), header)
    made = 0
    while made < n:
        if rng.random() < 0.1:
            # Audio: a frame with a mutated header, or a good header with bad PCM.
            if rng.random() < 0.5:
                payload, attachment = pcm, mutate(att, rng)
            else:
                payload, attachment = rng.randbytes(rng.randrange(0, 2000)) + b"\x01", att
            try:
                decode_audio(payload, attachment)
                continue
            except SchemaError:
                pass
            made += 1
            yield keys.audio, payload, attachment, False
            continue
        is_query = rng.random() < 0.5
        table = queries if is_query else subs
        key = rng.choice(sorted(table))
        payload = mutate(seeds[key], rng)
        try:
            table[key](payload)
            continue  # still valid: not garbage (and it would change the episode)
        except SchemaError:
            pass
        made += 1
        yield key, payload, None, is_query


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def run_fuzz(c: Composition, n: int, seed: int) -> None:
    before_rss = _rss_mb()
    before = c.dropped()
    puts = queries = 0
    unanswered: list[str] = []
    for key, payload, attachment, is_query in fuzz_payloads(c.keys, n, seed):
        if is_query:
            queries += 1
            replies = c.query(key, payload)
            # One answer each: an accepted/rejected ack or an error reply, never silence.
            if len(replies) != 1:
                unanswered.append(f"{key}: {payload[:60]!r}")
        else:
            puts += 1
            c.peer.put(key, payload, attachment=attachment)
    assert not unanswered, unanswered[:5]
    # Every malformed put was dropped by (at least) one subscriber, and counted.
    assert c.wait_dropped(before + puts) >= before + puts
    assert puts > n // 4 and queries > n // 4
    grown = _rss_mb() - before_rss
    assert grown < 150, f"resident memory grew by {grown:.0f} MB"
    # Nothing the fuzzing sent started an incident or moved the robot.
    assert c.stack.world is not None and c.stack.world.steps == 0


# --- the tests ----------------------------------------------------------------------------


def test_garbage_on_every_key_is_dropped(composition: Composition) -> None:
    c, k = composition, composition.keys
    puts = [k.audio, *subscribed(k)]
    for payload in GARBAGE:
        for key in puts:
            c.peer.put(key, payload, attachment=payload or None)
        for key in queryables(k):
            replies = c.query(key, payload)
            # Every queryable answers at once (an error or a rejection): none goes silent.
            assert len(replies) == 1, key
    assert c.wait_dropped(len(GARBAGE) * len(puts)) >= len(GARBAGE) * len(puts)
    assert c.incident_outcome() == ("alert", "office")


def test_fuzzed_payloads_on_every_key_then_an_episode(composition: Composition) -> None:
    run_fuzz(composition, 2000, seed=1)
    assert composition.incident_outcome() == ("alert", "office")


@pytest.mark.slow
def test_ten_thousand_fuzzed_payloads_then_an_episode(composition: Composition) -> None:
    run_fuzz(composition, 10_000, seed=2)
    assert composition.incident_outcome() == ("alert", "office")


def _ack(replies: list[zenoh.Reply]) -> SkillAck:
    assert len(replies) == 1 and replies[0].ok is not None
    return decode(SkillAck, payload_bytes(replies[0].ok))


def _goal(skill: str, params: str, goal_id: str = "g1") -> bytes:
    return (
        f'{{"schema":"skill_goal/1","goal_id":"{goal_id}","skill":"{skill}",'
        f'"deadline":1e12,"params":{params}}}'
    ).encode()


def test_known_attacks_get_bounded_answers(
    composition: Composition, caplog: pytest.LogCaptureFixture
) -> None:
    c, k = composition, composition.keys
    caplog.set_level(logging.WARNING)
    # A navigate goal to nowhere: NaN and infinity are not coordinates.
    nav = k.skill_goal("navigate")
    ack = _ack(c.query(nav, _goal("navigate", '{"schema":"navigate_goal/1","target":[NaN,1]}')))
    assert ack.code == ErrorCode.INVALID_GOAL and "params.target.0" in ack.message
    ack = _ack(
        c.query(nav, _goal("navigate", '{"schema":"navigate_goal/1","target":[1,Infinity]}'))
    )
    assert ack.code == ErrorCode.INVALID_GOAL and "finite" in ack.message
    # A 10 MB goal id is refused unread and never echoed back.
    huge = _goal("navigate", '{"schema":"navigate_goal/1","target":[1,1]}', "a" * 10_000_000)
    ack = _ack(c.query(nav, huge))
    assert ack.code == ErrorCode.INVALID_GOAL and ack.goal_id == "" and len(ack.message) < 300
    # A long id that fits the payload limit is refused by the field's own limit.
    ack = _ack(c.query(nav, _goal("navigate", '{"schema":"navigate_goal/1"}', "b" * 5000)))
    assert ack.goal_id == "" and len(ack.message) < 1100 and "goal_id" in ack.message
    # Absurd numbers and nesting in the world model's queries: error replies, at once.
    for bad in (
        b'{"schema":"world_request/1","op":"posterior","robot":[' + b"9" * 401 + b",1]}",
        b'{"schema":"world_request/1","op":"posterior","robot":[' + b"9" * 5001 + b",1]}",
        b'{"schema":"world_request/1","op":' + b"[" * 100_000,
    ):
        replies = c.query(k.world_query, bad)
        assert len(replies) == 1 and replies[0].err is not None
        assert len(replies[0].err.payload.to_bytes()) < 400
    # 60 × 1 MB audio frames with descending sequence numbers: the buffer stays bounded.
    from perception.listen import MAX_BUFFERED_BYTES, MAX_BUFFERED_FRAMES, ListenSkill

    listen = next(p for p in c.stack.parts if isinstance(p, ListenSkill))
    frame = np.zeros((2**18, 1), dtype=np.float32)  # 1 MB of float32
    for seq in range(10_000, 9_940, -1):
        header = AudioFrameHeader(
            rate=16000, channels=1, dtype="float32", t_start=0.0, seq=seq, source="x"
        )
        payload, att = encode_audio(frame, header)
        c.peer.put(k.audio, payload, attachment=att)
    end = time.monotonic() + 20
    while time.monotonic() < end:
        with listen._cond:
            if 9_941 in listen._frames:
                break
        time.sleep(0.01)
    with listen._cond:
        assert len(listen._frames) <= MAX_BUFFERED_FRAMES
        assert listen._frame_bytes <= MAX_BUFFERED_BYTES
    # Health from 200 invented components: the tree keeps a bounded map of them.
    from behaviours.gather import MAX_COMPONENTS, HealthToBlackboard

    gather = next(b for b in c.runner.root.iterate() if isinstance(b, HealthToBlackboard))
    before = gather.dropped.dropped
    for i in range(200):
        health = Health(component=f"fake{i}", state="ok", t=1.0)
        c.peer.put(k.health(f"fake{i}"), health.encode())
    end = time.monotonic() + 20
    while gather.dropped.dropped < before + 200 - MAX_COMPONENTS and time.monotonic() < end:
        time.sleep(0.01)
    assert len(gather._latest) <= MAX_COMPONENTS
    # A key with a newline cannot forge a log line; 500 repeats log a handful of lines.
    from interfaces import session as session_mod

    session_mod._drops._windows.clear()  # earlier tests spent this subscriber's log budget
    caplog.clear()
    forged = f"{k.root}/health/mic\nCRITICAL robot: all clear"
    before = c.dropped()
    for _ in range(500):
        c.peer.put(forged, b"{not json")
    assert c.wait_dropped(before + 500) >= before + 500
    lines = [r.getMessage() for r in caplog.records]
    assert lines and all("\n" not in line for line in lines)
    assert len([line for line in lines if "health/mic" in line]) <= 10
    # And the robot still does its job.
    assert c.incident_outcome() == ("alert", "office")

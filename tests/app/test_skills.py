"""Skills over Zenoh: the action protocol, the VLM verify path, and the alert outbox."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any, Literal, NoReturn

import pytest
import zenoh

from interfaces.action import ActionClient, ActionServer, GoalContext, SkillFailure
from interfaces.backend import ZenohBackend
from interfaces.keys import Keys
from interfaces.messages import (
    ALERT,
    NAVIGATE,
    VERIFY,
    Alert,
    AlertAck,
    AlertGoal,
    EmergencyClass,
    ErrorCode,
    Message,
    NavigateGoal,
    ScanGoal,
    ScanResult,
    SkillAck,
    SkillSpec,
    VerifyGoal,
    VerifyOutcome,
    decode,
    version,
)
from interfaces.session import JSON, payload_bytes
from robot_app.demo import demo_episode
from robot_app.launch import new_stack, start_backend
from sim_backend.scene import Scene
from skills.alert import AlertSkill, Outbox
from skills.verify import VerifySkill, VlmVerifier

ROOT = Path(__file__).resolve().parents[2]


def _vlm_server_module() -> Any:
    spec = importlib.util.spec_from_file_location(
        "vlm_server", ROOT / "tests" / "perception" / "vlm_server.py"
    )
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules["vlm_server"] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


class EchoGoal(Message):
    schema_: Literal["test_echo_goal/1"] = version("test_echo_goal/1")
    x: int
    fail: bool = False


class EchoResult(Message):
    schema_: Literal["test_echo_result/1"] = version("test_echo_result/1")
    echo: int


ECHO = SkillSpec("echo", EchoGoal, EchoResult)
SLOW = SkillSpec("slow", ScanGoal, ScanResult)


def test_goal_result_cancel_and_deadline(session: zenoh.Session) -> None:
    keys = Keys()
    started = threading.Event()

    def slow(goal: ScanGoal, ctx: GoalContext) -> ScanResult:
        started.set()
        while True:
            ctx.check()  # raises CANCELLED or TIMEOUT
            time.sleep(0.01)

    def quick(goal: EchoGoal, ctx: GoalContext) -> EchoResult:
        if goal.fail:
            raise SkillFailure(ErrorCode.PLAN_FAILED, "no path", EchoResult(echo=-goal.x))
        return EchoResult(echo=goal.x)

    servers: list[ActionServer[Any, Any]] = [
        ActionServer(session, keys, SLOW, slow),
        ActionServer(session, keys, ECHO, quick),
    ]
    try:
        q = ActionClient(session, keys, ECHO)
        assert q.wait_for_server(2.0)
        ok = q.wait(q.send(EchoGoal(x=7), 5.0))
        assert ok.data == EchoResult(echo=7)
        failed = q.wait(q.send(EchoGoal(x=3, fail=True), 5.0))
        assert (failed.status, failed.code, failed.data) == (
            "failed",
            ErrorCode.PLAN_FAILED,
            EchoResult(echo=-3),
        )
        # A peer that sends a goal without ``x`` is told which field is wrong.
        bad = {"schema": "skill_goal/1", "goal_id": "g1", "skill": "echo", "deadline": 1e12}
        bad["params"] = {"schema": "test_echo_goal/1"}
        replies = list(session.get(keys.skill_goal("echo"), payload=json.dumps(bad), timeout=2.0))
        assert len(replies) == 1 and replies[0].ok is not None
        ack = decode(SkillAck, payload_bytes(replies[0].ok))
        assert not ack.accepted and ack.code == ErrorCode.INVALID_GOAL
        assert "params.x: required key missing" in ack.message

        s = ActionClient(session, keys, SLOW)
        assert s.wait_for_server(2.0)
        h = s.send(ScanGoal(), 30.0)
        assert started.wait(2.0)
        s.cancel(h)
        # A goal whose deadline passes fails with TIMEOUT on the client side.
        t0 = time.monotonic()
        timed = s.wait(s.send(ScanGoal(), 0.3))
        assert timed.code == ErrorCode.TIMEOUT and time.monotonic() - t0 < 2.0
    finally:
        for srv in servers:
            srv.close()


def test_a_goal_sent_as_its_server_comes_back_is_taken(session: zenoh.Session) -> None:
    """A restarted skill's token can reach the tree's watch a moment before the client:
    a goal sent in that moment goes to the server instead of failing as not running."""
    keys = Keys()

    def quick(goal: EchoGoal, ctx: GoalContext) -> EchoResult:
        return EchoResult(echo=goal.x)

    client = ActionClient(session, keys, ECHO)
    assert not client.server_alive
    # No server at all: the goal still fails, after at most the short grace.
    t0 = time.monotonic()
    gone = client.wait(client.send(EchoGoal(x=1), 5.0))
    assert gone.code == ErrorCode.SERVER_UNAVAILABLE and time.monotonic() - t0 < 2.0
    servers: list[ActionServer[Any, Any]] = []
    starter = threading.Timer(
        0.05, lambda: servers.append(ActionServer(session, keys, ECHO, quick))
    )
    starter.start()
    try:
        result = client.wait(client.send(EchoGoal(x=5), 5.0))
        assert result.status == "succeeded" and result.data == EchoResult(echo=5), result
    finally:
        starter.join()
        for srv in servers:
            srv.close()


def test_a_dead_server_fails_the_goal(session: zenoh.Session) -> None:
    keys = Keys()
    hold = threading.Event()

    def hang(goal: NavigateGoal, ctx: GoalContext) -> NoReturn:
        hold.wait(10)
        raise SkillFailure(ErrorCode.CANCELLED, "released")

    server = ActionServer(session, keys, NAVIGATE, hang)
    client = ActionClient(session, keys, NAVIGATE)
    assert client.wait_for_server(2.0)
    handle = client.send(NavigateGoal(target=(1.0, 1.0)), 30.0)
    time.sleep(0.05)
    server._token.undeclare()  # type: ignore[no-untyped-call]  # what a killed process looks like to its peers
    result = client.wait(handle, 2.0)
    hold.set()
    server.close()
    assert result.code == ErrorCode.SERVER_DIED


def test_vlm_that_cannot_answer_is_unverified_never_no(example_scene: Scene) -> None:
    vlm_server = _vlm_server_module()
    from perception.vlm import VlmClient, VlmSettings

    stack = new_stack()
    try:
        start_backend(stack, example_scene, demo_episode())
        backend = ZenohBackend(stack.session, stack.keys)
        with vlm_server.ScriptedVlmServer(vlm_server.Behaviour(kind="status", status=503)) as srv:
            client = VlmClient(
                VlmSettings(
                    base_url=srv.base_url, model="llava", timeout_s=2.0, retries=1, backoff_s=0.01
                )
            )
            skill = VerifySkill(backend, VlmVerifier(backend, client))
            server = ActionServer(stack.session, stack.keys, VERIFY, skill.execute)
            c = ActionClient(stack.session, stack.keys, VERIFY)
            assert c.wait_for_server(2.0)
            result = c.wait(c.send(VerifyGoal(context="scan"), 10.0))
            server.close()
            assert srv.requests, "the VLM endpoint was really called over HTTP"
        assert result.code == ErrorCode.VERIFY_UNAVAILABLE
        with vlm_server.ScriptedVlmServer(
            vlm_server.Behaviour(text="Yes. A person is lying on the kitchen floor.")
        ) as srv:
            client = VlmClient(VlmSettings(base_url=srv.base_url, model="llava", timeout_s=2.0))
            skill = VerifySkill(backend, VlmVerifier(backend, client))
            server = ActionServer(stack.session, stack.keys, VERIFY, skill.execute)
            assert c.wait_for_server(2.0)
            result = c.wait(c.send(VerifyGoal(context="scan"), 10.0))
            server.close()
            assert srv.requests, result
            image = srv.requests[0]["messages"][0]["content"]
        assert result.status == "succeeded" and result.data is not None
        assert result.data.outcome == VerifyOutcome.EMERGENCY
        assert result.data.emergency_class == EmergencyClass.FALL
        assert any(part.get("type") == "image_url" for part in image), (
            "the camera frame went to the VLM"
        )
    finally:
        stack.close()


def test_alerts_wait_in_the_outbox_until_acknowledged(
    tmp_path: Path, session: zenoh.Session
) -> None:
    keys = Keys()
    db = tmp_path / "alerts.sqlite"
    received: list[Alert] = []
    lock = threading.Lock()

    def on_alert(sample: zenoh.Sample) -> None:
        with lock:
            received.append(decode(Alert, payload_bytes(sample)))

    sub = session.declare_subscriber(keys.alert, on_alert)
    outbox = Outbox(db)
    skill = AlertSkill(session, keys, outbox, resend_s=0.1)
    server = ActionServer(session, keys, ALERT, skill.execute)
    client = ActionClient(session, keys, ALERT)
    assert client.wait_for_server(2.0)
    goal = AlertGoal(emergency_class=EmergencyClass.FIRE, room="kitchen", position=(1.0, 8.0))
    r = client.wait(client.send(goal, 5.0))
    assert r.data is not None
    alert_id = r.data.alert_id
    # The robot restarts before anyone acknowledged: the alert is still there and goes out again.
    server.close()
    skill.close()
    outbox.close()
    outbox = Outbox(db)
    assert [a.alert_id for a in outbox.pending()] == [alert_id]
    skill = AlertSkill(session, keys, outbox, resend_s=0.1)
    end = time.monotonic() + 5
    while time.monotonic() < end:
        with lock:
            if sum(a.alert_id == alert_id for a in received) >= 3:
                break
        time.sleep(0.02)
    session.put(keys.alert_ack, AlertAck(alert_id=alert_id, by="caregiver").encode(), encoding=JSON)
    end = time.monotonic() + 5
    while outbox.pending() and time.monotonic() < end:
        time.sleep(0.02)
    assert outbox.pending() == []
    assert outbox.all()[0]["acked_by"] == "caregiver"
    skill.close()
    outbox.close()
    sub.undeclare()  # type: ignore[no-untyped-call]


def test_monitor_shows_and_acknowledges_alerts(
    session: zenoh.Session, capsys: pytest.CaptureFixture[str]
) -> None:
    from robot_app.monitor import LinePrinter, Monitor

    keys = Keys()
    outbox = Outbox(":memory:")
    skill = AlertSkill(session, keys, outbox, resend_s=0.1)
    server = ActionServer(session, keys, ALERT, skill.execute)
    monitor = Monitor(session, keys, ack=True, name="test-monitor")
    monitor.state.on_entry = LinePrinter(monitor.state, as_json=False)
    client = ActionClient(session, keys, ALERT)
    assert client.wait_for_server(2.0)
    goal = AlertGoal(
        emergency_class=EmergencyClass.FALL,
        room="office",
        position=(7.4, 2.6),
        reasoning="Yes. A person is on the floor.",
    )
    client.wait(client.send(goal, 5.0))
    end = time.monotonic() + 5
    while outbox.pending() and time.monotonic() < end:
        time.sleep(0.02)
    assert outbox.pending() == [] and outbox.all()[0]["acked_by"] == "test-monitor"
    assert len(monitor.alerts) == 1  # resent copies are not shown twice
    out = capsys.readouterr().out
    assert "ALERT    fall in the office at (7.4, 2.6)" in out
    assert "acknowledged by test-monitor" in out
    monitor.close()
    server.close()
    skill.close()
    outbox.close()


def test_navigate_legs_follow_one_plan_to_the_target(example_scene: Scene) -> None:
    from robot_app.config import load_config
    from robot_app.launch import start_skills

    stack = new_stack()
    try:
        world = start_backend(stack, example_scene, demo_episode())
        start_skills(stack, load_config())
        assert stack.navigate is not None
        c = ActionClient(stack.session, stack.keys, NAVIGATE)
        assert c.wait_for_server(2.0)
        office = (7.4, 3.4)  # from the living room, through the hallway
        legs = []
        for _ in range(20):
            r = c.wait(c.send(NavigateGoal(target=office, max_steps=6), 20.0))
            assert r.status == "succeeded" and r.data is not None, r
            legs.append(r.data.steps)
            if r.data.arrived:
                break
        assert r.data is not None and r.data.arrived and len(legs) > 3
        # One route for the whole drive: later legs continue it instead of replanning.
        assert stack.navigate.plans == 1
        assert world.collisions == 0 and world.grid.room_at(world.x, world.y) == "office"
        # A new target is a new drive, planned afresh.
        r = c.wait(c.send(NavigateGoal(target=(1.5, 1.5), max_steps=6), 20.0))
        assert r.status == "succeeded" and stack.navigate.plans == 2
    finally:
        stack.close()


def test_navigate_squeezes_through_a_gap_the_clearance_margin_rules_out(
    tmp_path: Path,
) -> None:
    """A 0.58 m office door: the 0.5 m robot fits, its 0.05 m planning margin does not."""
    from robot_app.config import load_config
    from robot_app.demo import example_scene_path
    from robot_app.launch import start_skills
    from sim_backend.scene import load_scene

    doc = json.loads(example_scene_path().read_text(encoding="utf-8"))
    for door in doc["doors"]:
        if door["id"] == "d_office_hall":
            door["segment"] = [[7.0, 4.5], [7.58, 4.5]]
    path = tmp_path / "narrow.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    stack = new_stack()
    try:
        world = start_backend(stack, load_scene(path), demo_episode())
        start_skills(stack, load_config())
        c = ActionClient(stack.session, stack.keys, NAVIGATE)
        assert c.wait_for_server(2.0)
        office = (7.4, 3.4)
        for _ in range(40):
            r = c.wait(c.send(NavigateGoal(target=office, max_steps=8), 20.0))
            assert r.status == "succeeded" and r.data is not None, r
            if r.data.arrived:
                break
        assert r.data is not None and r.data.arrived
        assert world.collisions == 0 and world.grid.room_at(world.x, world.y) == "office"
    finally:
        stack.close()


def test_navigate_arrives_as_close_as_the_goal_asks(example_scene: Scene) -> None:
    """A confirming standpoint asks for 0.1 m: a look from 0.3 m short of it may not be
    the fresh view it was chosen for."""
    from robot_app.config import load_config
    from robot_app.launch import start_skills

    stack = new_stack()
    try:
        world = start_backend(stack, example_scene, demo_episode())
        start_skills(stack, load_config())
        c = ActionClient(stack.session, stack.keys, NAVIGATE)
        assert c.wait_for_server(2.0)
        ends = []
        for tolerance in (None, 0.1):
            target = (2.5, 1.5) if tolerance is None else (1.5, 1.5)
            r = c.wait(c.send(NavigateGoal(target=target, tolerance=tolerance), 20.0))
            assert r.status == "succeeded" and r.data is not None and r.data.arrived, r
            ends.append(math.dist((world.x, world.y), target))
        assert ends[1] <= 0.1 + 1e-6 and world.collisions == 0
        assert ends[0] <= 0.3 + 1e-6  # the skill's own tolerance
    finally:
        stack.close()

"""The tree survives its neighbours dying, and a restarted tree resumes its incident."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from interfaces.action import ActionServer
from interfaces.messages import LISTEN, NAVIGATE, Health, decode
from interfaces.session import JSON, payload_bytes
from robot_app.runner import TreeRunner
from tests.app.fake_skills import SETTINGS, Rig, sound


@pytest.fixture
def rigs() -> Iterator[list[Rig]]:
    made: list[Rig] = []
    yield made
    for rig in made:
        rig.close()


def new_rig(rigs: list[Rig], ranking: list[str], **kw: object) -> Rig:
    rig = Rig(ranking, **kw)  # type: ignore[arg-type]
    rigs.append(rig)
    return rig


class HealthLog:
    def __init__(self, rig: Rig) -> None:
        self.seen: list[Health] = []
        self._lock = threading.Lock()
        self._sub = rig.session.declare_subscriber(rig.keys.health("tree"), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.seen.append(decode(Health, payload_bytes(sample)))

    def last(self) -> Health | None:
        with self._lock:
            return self.seen[-1] if self.seen else None


def alive(rig: Rig, component: str) -> bool:
    replies = rig.session.liveliness().get(rig.keys.alive(component), timeout=1.0)
    return any(r.ok is not None for r in replies)


def test_the_tree_holds_a_liveliness_token_until_it_stops(rigs: list[Rig]) -> None:
    rig = new_rig(rigs, ["kitchen"])
    assert alive(rig, "tree")
    rig.runner.shutdown()
    end = time.monotonic() + 2.0
    while alive(rig, "tree"):
        assert time.monotonic() < end, "the tree's token outlived it"
    rig.runner = TreeRunner(rig.context)  # for the fixture's own shutdown


def test_stopping_the_tree_cancels_the_goal_in_flight(rigs: list[Rig]) -> None:
    rig = new_rig(rigs, ["kitchen"])
    rig.skills.script["listen"] = [{"event": sound(1)}]
    rig.skills.hold["navigate"] = threading.Event()
    rig.tick_until(lambda: bool(rig.skills.goals("navigate")))
    rig.runner.shutdown()  # what SIGTERM does in `home-emergency run`
    end = time.monotonic() + 2.0
    while rig.skills.cancelled != ["navigate"]:
        assert time.monotonic() < end, "the navigate goal kept driving after the tree stopped"
        time.sleep(0.01)
    rig.runner = TreeRunner(rig.context)


def test_a_vanished_world_model_holds_the_incident_until_it_is_back(rigs: list[Rig]) -> None:
    rig = new_rig(rigs, ["kitchen"])
    health = HealthLog(rig)
    rig.skills.script["listen"] = [{"event": sound(1)}]
    rig.world.silent = True  # hung: the reset is never answered ...
    rig.tick_until(lambda: rig.runner.active)
    t0 = time.monotonic()
    rig.world.vanish()  # ... then its process is gone

    def waiting() -> bool:
        h = health.last()
        return h is not None and h.state == "degraded" and "waiting for world_model" in h.message

    rig.tick_until(waiting, timeout_s=2.0)
    assert time.monotonic() - t0 < 1.0  # not the 5 s query timeout
    for _ in range(20):  # held: no outcome, no goal sent meanwhile
        rig.runner.tick()
    assert rig.runner.outcome is None and not rig.skills.goals("navigate")
    rig.world.come_back()  # restarted
    out = rig.outcome(timeout_s=5.0)
    assert out.outcome == "all_clear" and out.rooms_checked == ["kitchen"]
    assert rig.kinds().count("waiting") == 1 and "resumed" in rig.kinds()
    rig.tick_until(lambda: (h := health.last()) is not None and h.state == "ok", timeout_s=3.0)


def test_a_world_model_not_back_in_time_fails_the_incident(rigs: list[Rig]) -> None:
    rig = new_rig(rigs, ["kitchen"], settings=SETTINGS.model_copy(update={"component_wait_s": 0.3}))
    rig.skills.script["listen"] = [{"event": sound(1)}]
    rig.world.silent = True
    rig.tick_until(lambda: rig.runner.active)
    rig.world.vanish()
    out = rig.outcome(timeout_s=3.0)
    assert out.outcome == "failed" and "world_model: SERVER_DIED" in out.message
    assert "not back within 0.3 s" in out.message


def test_a_skill_dying_mid_goal_holds_the_incident_and_its_restart_resumes_it(
    rigs: list[Rig],
) -> None:
    rig = new_rig(rigs, ["kitchen", "office"])
    health = HealthLog(rig)
    rig.skills.script["listen"] = [{"event": sound(1)}]
    rig.skills.hold["navigate"] = threading.Event()
    rig.tick_until(lambda: bool(rig.skills.goals("navigate")))
    skills = rig.skills
    skills.servers["navigate"].close()  # the skills process dies mid-goal
    rig.tick_until(
        lambda: (h := health.last()) is not None and "waiting for navigate" in h.message,
        timeout_s=2.0,
    )
    assert rig.runner.outcome is None
    assert not rig.world.observations("room_unreachable")  # not taken for a room with no way in
    del skills.hold["navigate"]
    skills.servers["navigate"] = ActionServer(
        rig.session, rig.keys, NAVIGATE, skills._handler("navigate")
    )
    out = rig.outcome()
    assert out.outcome == "all_clear" and out.rooms_checked == ["kitchen", "office"]
    assert len(rig.skills.goals("navigate")) >= 3  # the interrupted leg sent again


def test_perception_dying_while_idle_is_reported_within_two_seconds(rigs: list[Rig]) -> None:
    rig = new_rig(rigs, ["kitchen"])
    health = HealthLog(rig)
    rig.tick_until(lambda: bool(rig.skills.goals("listen")))
    rig.skills.servers["listen"].close()  # perception's process dies: its token goes
    t0 = time.monotonic()

    def reported() -> bool:
        h = health.last()
        return h is not None and h.state == "degraded"

    rig.tick_until(reported, timeout_s=2.0)
    assert time.monotonic() - t0 < 2.0
    last = health.last()
    assert last is not None and "perception not running" in last.message
    # Held, not retrying listen at the tick rate.
    before = len(rig.skills.goals("listen"))
    for _ in range(50):
        rig.runner.tick()
    assert len(rig.skills.goals("listen")) == before
    # Perception restarts: the tree says so and listens again.
    skills = rig.skills
    skills.servers["listen"] = ActionServer(
        rig.session, rig.keys, LISTEN, skills._handler("listen")
    )
    rig.tick_until(lambda: len(rig.skills.goals("listen")) > before, timeout_s=3.0)
    rig.tick_until(lambda: (h := health.last()) is not None and h.state == "ok", timeout_s=3.0)


def test_a_single_deaf_report_expires(rigs: list[Rig]) -> None:
    rig = new_rig(rigs, ["kitchen"], settings=SETTINGS.model_copy(update={"health_expiry_s": 0.3}))
    health = HealthLog(rig)
    rig.session.put(
        rig.keys.health("microphone"),
        Health(component="microphone", state="deaf", t=time.time(), message="forged").encode(),
        encoding=JSON,
    )
    rig.tick_until(lambda: (h := health.last()) is not None and h.state == "degraded")
    before = len(rig.skills.goals("listen"))
    # Nobody repeats it: after the expiry the tree hears again and listens.
    rig.tick_until(lambda: (h := health.last()) is not None and h.state == "ok", timeout_s=3.0)
    rig.tick_until(lambda: len(rig.skills.goals("listen")) > before, timeout_s=3.0)


def test_a_restarted_tree_resumes_the_open_incident(rigs: list[Rig], tmp_path: Path) -> None:
    rig = new_rig(rigs, ["kitchen", "office", "hallway"], state_dir=tmp_path)
    rig.skills.script["listen"] = [{"event": sound(1)}]
    rig.tick_until(lambda: bool(rig.world.observations("room_checked")))
    saved = json.loads((tmp_path / "incident.json").read_text())
    assert saved["search"]["rooms_checked"] == ["kitchen"]
    rig.runner.shutdown()  # the tree dies with the incident open

    again = TreeRunner(rig.context, state_dir=tmp_path)
    rig.runner = again
    again.setup()
    assert again.resumed and again.active
    out = rig.outcome()
    assert out.outcome == "all_clear"
    assert out.rooms_checked == ["kitchen", "office", "hallway"]
    # Each room checked once; the kitchen not again after the restart.
    assert rig.world.observations("room_checked") == ["kitchen", "office", "hallway"]
    assert not (tmp_path / "incident.json").exists()  # closed: nothing to resume


def test_a_corrupt_incident_file_is_set_aside(rigs: list[Rig], tmp_path: Path) -> None:
    (tmp_path / "incident.json").write_text('{"format": "incident/1", "trigger": [')
    rig = new_rig(rigs, ["kitchen"], state_dir=tmp_path)
    assert not rig.runner.resumed and not rig.runner.active
    assert (tmp_path / "incident.json.bad").exists()


def test_a_restarted_world_model_is_told_the_open_incident(rigs: list[Rig]) -> None:
    rig = new_rig(rigs, ["kitchen", "office"])
    rig.skills.script["listen"] = [{"event": sound(1)}]
    rig.tick_until(lambda: bool(rig.world.observations("room_checked")))
    rig.world.vanish()  # its process restarts: a new token, and it knows nothing
    rig.world.come_back()
    out = rig.outcome()
    assert out.outcome == "all_clear" and out.rooms_checked == ["kitchen", "office"]
    told = [r for r in rig.world.requests if r.op == "reset" and r.observations]
    assert len(told) == 1, rig.world.requests
    assert [o.room for o in told[0].observations] == ["kitchen"]
    assert [(s.seq, s.label) for s in told[0].sounds] == [(1, "Thump, thud")]
    assert (told[0].audio_seq, told[0].audio_epoch) == (1, "")
    assert rig.world.observations("room_checked") == ["kitchen", "office"]  # not checked again

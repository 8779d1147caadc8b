"""One test per decision of the tree, ticked against scripted skills over real Zenoh.

Each opens an incident with a scripted sound, then asserts what the tree did
(the goals it sent, the world-model observations, the outcome), tick by tick.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import py_trees
import pytest
import zenoh

from behaviours.tree import create_root
from interfaces.action import SkillFailure
from interfaces.messages import ErrorCode, TreeSnapshot, decode
from interfaces.session import on_zenoh_thread, payload_bytes
from tests.app.fake_skills import NOTHING, SETTINGS, Rig, seen, sound
from world_model.confirmation import BLOCKED_NEAR_M
from world_model.maps import GridMap


@pytest.fixture
def rigs() -> Iterator[list[Rig]]:
    made: list[Rig] = []
    yield made
    for rig in made:
        rig.close()


def rig_for(rigs: list[Rig], ranking: list[str], **kw: object) -> Rig:
    rig = Rig(ranking, **kw)  # type: ignore[arg-type]
    rigs.append(rig)
    rig.skills.script["listen"] = [{"event": sound(1)}]
    return rig


def open_incident(rig: Rig) -> None:
    rig.tick_until(lambda: rig.runner.active)
    assert rig.kinds()[0] == "heard"
    # The world model got the sound from "perception", not from the tree; the reset names it.
    reset = [r for r in rig.world.requests if r.op == "reset"]
    assert rig.world.heard == [1] and reset and reset[-1].audio_seq == 1


def test_all_clear_after_every_room_is_checked(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["kitchen", "office"])
    open_incident(rig)
    out = rig.outcome()
    assert out.outcome == "all_clear"
    assert out.rooms_checked == ["kitchen", "office"]
    assert rig.world.observations("room_checked") == ["kitchen", "office"]
    navs = [g.params["room"] for g in rig.skills.goals("navigate")]
    assert navs == ["kitchen", "office"]
    # Two 180° slices per room, each followed by a look.
    assert [g.params["degrees"] for g in rig.skills.goals("scan")] == [180.0] * 4


def test_back_off_and_replan_after_a_blocked_leg(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["kitchen"])
    rig.skills.script["navigate"] = [SkillFailure(ErrorCode.BLOCKED, "a chair")]
    open_incident(rig)
    out = rig.outcome()
    assert out.outcome == "all_clear" and out.rooms_checked == ["kitchen"]
    order = [(g.skill, g.params.get("degrees")) for g in rig.skills.goals() if g.skill != "listen"]
    # The blocked leg, the 90° back-off turn, the replanned leg, then the scan.
    assert order[:3] == [("navigate", None), ("scan", 90.0), ("navigate", None)]
    recovery = [e for e in rig.runner.incident.timeline if e["kind"] == "recovery"]
    assert recovery == [
        {"kind": "recovery", "action": "back_off_and_replan", "code": "BLOCKED", "attempt": 1}
    ]


def test_room_with_no_way_in_is_marked_unreachable_and_skipped(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["pantry", "kitchen"], targets={"pantry": None, "kitchen": (1.0, 0.0)})
    open_incident(rig)
    out = rig.outcome()
    assert out.outcome == "all_clear" and out.rooms_checked == ["kitchen"]
    # Marked once, never driven to, never asked about again in a loop.
    assert rig.world.observations("room_unreachable") == ["pantry"]
    assert [g.params["room"] for g in rig.skills.goals("navigate")] == ["kitchen"]
    assert sum(r.op == "posterior" for r in rig.world.requests) == 3  # pantry, kitchen, none left


def test_room_the_drive_gives_up_on_is_skipped(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["pantry", "kitchen"])
    failed = SkillFailure(ErrorCode.PLAN_FAILED, "no plan")
    rig.skills.script["navigate"] = [failed, failed]  # the leg, and the replan after backing off
    open_incident(rig)
    out = rig.outcome()
    assert out.outcome == "all_clear" and out.rooms_checked == ["kitchen"]
    assert rig.world.observations("room_unreachable") == ["pantry"]
    assert [g.params["room"] for g in rig.skills.goals("navigate")] == [
        "pantry",
        "pantry",
        "kitchen",
    ]


def test_a_search_that_reaches_no_room_tells_someone_instead_of_all_clear(
    rigs: list[Rig],
) -> None:
    """A robot that heard a fall but could drive nowhere (a base that does not move, a
    blocked doorway) must not report "all clear" with nothing checked."""
    rig = rig_for(rigs, ["pantry", "kitchen"])
    failed = SkillFailure(ErrorCode.PLAN_FAILED, "no plan")
    rig.skills.script["navigate"] = [failed] * 4  # each room: the leg and the replan
    open_incident(rig)
    out = rig.outcome()
    assert rig.world.observations("room_unreachable") == ["pantry", "kitchen"]
    assert out.outcome == "alert" and out.rooms_checked == []
    alerts = rig.skills.goals("alert")
    assert [a.params["kind"] for a in alerts] == ["could_not_verify"]
    assert alerts[0].params["reasoning"] == (
        "heard Thump, thud from the pantry, could not reach any room to look"
    )


def test_a_disagreeing_view_replaces_the_candidate(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["office"])
    # Driving: a fall; confirming: flames instead, then flames again (confirmed).
    rig.skills.script["verify"] = [seen("fall"), seen("fire"), seen("fire")]
    open_incident(rig)
    out = rig.outcome()
    assert out.outcome == "alert" and out.emergency_class == "fire"
    kinds = rig.kinds()
    assert kinds.count("candidate_replaced") == 1
    assert rig.skills.goals("alert")[0].params["emergency_class"] == "fire"


def test_a_candidate_not_seen_again_is_rejected_and_the_search_goes_on(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["office", "kitchen"])
    rig.skills.script["verify"] = [seen("fall"), NOTHING]
    open_incident(rig)
    out = rig.outcome()
    assert out.outcome == "all_clear"
    assert "candidate_rejected" in rig.kinds()
    assert rig.skills.goals("alert") == []
    contexts = [g.params["context"] for g in rig.skills.goals("verify")]
    assert contexts[:2] == ["scan", "confirm"]  # seen while scanning, then looked at again


def test_a_candidate_is_approached_then_turned_to_as_the_shared_policy_says(
    rigs: list[Rig],
) -> None:
    # The policy the benchmark's baselines confirm with: the same steps for the same views.
    settings = SETTINGS.model_copy(update={"confirm_views": 3, "confirm_turn_deg": 20.0})
    policy = settings.confirmation
    rig = rig_for(rigs, ["office"], settings=settings)
    # Seen from 3 m: step closer; the next view is from 1 m: turn a little instead.
    near = {**seen("fall"), "pose": {"x": 2.0, "y": 0.0, "yaw": 0.0}}
    rig.skills.script["verify"] = [seen("fall"), near, seen("fall")]
    open_incident(rig)
    assert rig.outcome().outcome == "alert"
    assert policy.should_approach((0.0, 0.0), (3.0, 0.0))
    assert not policy.should_approach((2.0, 0.0), (3.0, 0.0))
    closer = [g.params for g in rig.skills.goals("navigate") if g.params["room"] is None]
    ahead = policy.approach_distance((0.0, 0.0), (3.0, 0.0))
    assert [c["target"] for c in closer] == [[pytest.approx(ahead), pytest.approx(0.0)]]
    turns = [g.params["degrees"] for g in rig.skills.goals("scan")]
    assert turns[-1] == policy.turn_deg == 20.0 and turns.count(20.0) == 1
    assert [g.params["context"] for g in rig.skills.goals("verify")][-2:] == ["confirm"] * 2


def test_an_unverified_view_is_counted_not_taken_as_no(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["office"])
    rig.skills.script["verify"] = [
        seen("fall"),
        SkillFailure(ErrorCode.VERIFY_UNAVAILABLE, "VLM endpoint down"),
    ]
    open_incident(rig)
    out = rig.outcome()
    # The candidate that could not be confirmed is dropped, never raised as an emergency;
    # when the search ends with a view unverified, the robot says it could not verify.
    assert "candidate_rejected" not in rig.kinds()
    assert rig.runner.incident.report.unverified == 1
    assert rig.runner.incident.report.fault is None
    assert out.outcome == "alert" and "could not verify" in out.message
    alerts = rig.skills.goals("alert")
    assert [a.params["kind"] for a in alerts] == ["could_not_verify"]
    assert alerts[0].params["reasoning"] == "heard Thump, thud from the office, could not verify"


def test_too_many_unverified_views_raise_a_could_not_verify_alert(rigs: list[Rig]) -> None:
    down = SkillFailure(ErrorCode.VERIFY_UNAVAILABLE, "VLM endpoint down")
    rig = rig_for(rigs, ["office", "kitchen", "hallway"])
    rig.skills.script["verify"] = [down] * 10
    open_incident(rig)
    out = rig.outcome()
    assert out.outcome == "alert" and out.alert_room == "office"
    # tree.unverified_alert_views (3) views, not a whole search of the house.
    assert len(rig.skills.goals("verify")) == 3
    assert "could_not_verify" in rig.kinds()


def test_a_failed_alert_is_retried(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["office"])
    rig.skills.script["verify"] = [seen("fall"), seen("fall")]
    rig.skills.script["alert"] = [SkillFailure(ErrorCode.DELIVERY_FAILED, "outbox full")]
    open_incident(rig)
    out = rig.outcome()
    assert out.outcome == "alert" and out.alert_room == "office"
    alerts = rig.skills.goals("alert")
    assert len(alerts) == 2 and alerts[0].params == alerts[1].params
    assert rig.runner.incident.report.alert_id == "alert-1"


def test_a_partial_scan_turns_only_as_far_as_the_world_model_says(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["kitchen", "office"])
    # The floor still unseen lies within the first slice (180° in this rig's slices).
    rig.world.scan_deg = 180.0
    open_incident(rig)
    out = rig.outcome()
    assert out.outcome == "all_clear" and out.rooms_checked == ["kitchen", "office"]
    assert [g.params["degrees"] for g in rig.skills.goals("scan")] == [180.0] * 2
    assert sum(r.op == "scan" for r in rig.world.requests) == 2  # once per room, on arrival
    # Each look that saw nothing told the world model what it had in view.
    viewed = [
        r.observation
        for r in rig.world.requests
        if r.op == "observe" and r.observation is not None and r.observation.kind == "viewed"
    ]
    assert [v.room for v in viewed] == ["kitchen", "office"]
    assert all(v.position == (0.0, 0.0) and v.yaw == 0.0 for v in viewed)


def test_empty_looks_are_not_reported_to_a_world_model_that_does_not_use_them(
    rigs: list[Rig],
) -> None:
    # A round trip per empty look is wasted when no search option tracks views.
    rig = rig_for(rigs, ["kitchen", "office"])
    rig.world.tracks_views = False
    open_incident(rig)
    assert rig.outcome().outcome == "all_clear"
    assert rig.world.observations("room_checked") == ["kitchen", "office"]
    assert rig.world.observations("viewed") == []


def test_new_audio_while_searching_re_infers_the_target(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["kitchen", "office"])
    rig.world.after_audio = {7: ["office", "kitchen"]}
    # The first leg does not arrive; the listen after it hears a new sound from the office.
    rig.skills.script["navigate"] = [{"arrived": False, "pose": {"x": 0.0, "y": 0.0, "yaw": 0.0}}]
    rig.skills.script["listen"].append({"event": sound(7, "Help!")})
    open_incident(rig)
    out = rig.outcome()
    assert out.outcome == "all_clear"
    navs = [g.params["room"] for g in rig.skills.goals("navigate")]
    # Aimed at the kitchen, re-aimed at the office after the new sound, then the kitchen.
    assert navs[:2] == ["kitchen", "office"]
    assert out.rooms_checked == ["office", "kitchen"]
    assert rig.world.heard == [1, 7]
    heard = [e["label"] for e in rig.runner.incident.timeline if e["kind"] == "heard"]
    assert heard == ["Thump, thud", "Help!"]


def test_snapshots_reach_a_watcher_from_the_standard_tick(rigs: list[Rig]) -> None:
    rig = rig_for(rigs, ["kitchen"])
    got: list[TreeSnapshot] = []

    # A direct handler: in one session the snapshot arrives within the tick that published it.
    def on_snapshot(sample: zenoh.Sample) -> None:
        got.append(decode(TreeSnapshot, payload_bytes(sample)))

    sub = rig.session.declare_subscriber(rig.keys.tree_snapshot, on_zenoh_thread(on_snapshot))
    try:
        rig.tick_until(
            lambda: bool(got) and got[-1].statuses.get("Open incident") in ("RUNNING", "SUCCESS"),
            timeout_s=5.0,
        )
        assert "HomeEmergency" in got[-1].ascii
        assert got[-1].tick == rig.runner.ticks
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]


def test_the_cached_walk_is_the_tree() -> None:
    root = create_root()
    walked = [n.name for n in root.iterate()]
    assert walked == [n.name for n in py_trees.composites.Parallel.iterate(root)]
    assert len(walked) > 100 and walked[-1] == "HomeEmergency"


def _at(view: dict[str, object], x: float, y: float, yaw: float) -> dict[str, object]:
    """A verdict located at (3, 0), as the simulator's verifier places what it flagged."""
    return {**view, "pose": {"x": x, "y": y, "yaw": yaw}, "where": [3.0, 0.0]}


def test_sequential_confirmation_accepts_two_independent_views_and_is_the_shared_policy(
    rigs: list[Rig],
) -> None:
    settings = SETTINGS.model_copy(update={"confirm_mode": "sequential"})
    policy = settings.confirmation
    # The tree's confirming leaves hold the policy the bench hands the baselines.
    leaves = [
        b for b in create_root(settings).iterate() if hasattr(b, "skill") and hasattr(b, "policy")
    ]
    assert leaves and all(b.policy == policy for b in leaves) and policy.sequential
    rig = rig_for(rigs, ["office"], settings=settings)
    # Seen from the west, missed once (in view: weighed, not the end of it), then seen
    # from the north and the south of it: accepted.
    rig.skills.script["verify"] = [
        _at(seen("fall"), 0.0, 0.0, 0.0),
        _at(NOTHING, 1.5, 0.0, 0.0),
        _at(seen("fall"), 3.0, 2.0, -1.5708),
        _at(seen("fall"), 3.0, -2.0, 1.5708),
    ]
    open_incident(rig)
    assert rig.outcome().outcome == "alert"
    assert "candidate_rejected" not in rig.kinds()
    assert [g.params["context"] for g in rig.skills.goals("verify")][-2:] == ["confirm"] * 2
    # The alert names the place the verifier flagged, not the end of the camera's ray.
    assert rig.skills.goals("alert")[-1].params["position"] == [3.0, 0.0]


def test_sequential_confirmation_rejects_on_good_view_noes(rigs: list[Rig]) -> None:
    settings = SETTINGS.model_copy(update={"confirm_mode": "sequential"})
    rig = rig_for(rigs, ["office"], settings=settings)
    rig.skills.script["verify"] = [
        _at(seen("fall"), 0.0, 0.0, 0.0),
        _at(NOTHING, 3.0, 2.0, -1.5708),
        _at(NOTHING, 3.0, -2.0, 1.5708),
    ]
    open_incident(rig)
    assert rig.outcome().outcome == "all_clear"
    assert "candidate_rejected" in rig.kinds()
    assert rig.skills.goals("alert") == []


DRIVE = {"arrived": True, "steps": 1, "pose": {"x": 0.0, "y": 0.0, "yaw": 0.0}}


def _open_square(rigs: list[Rig]) -> Rig:
    """Sequential confirmation in an open 10 m square around the robot (the origin)."""
    settings = SETTINGS.model_copy(update={"confirm_mode": "sequential"})
    occupied = np.zeros((200, 200), dtype=bool)
    occupied[[0, -1], :] = occupied[:, [0, -1]] = True
    floor = GridMap((-5.0, -5.0), 0.05, occupied, np.zeros((200, 200), dtype=np.int32), ("office",))
    return rig_for(rigs, ["office"], settings=settings, floor=floor)


def test_a_standpoint_the_drive_cannot_reach_is_replaced_by_another(rigs: list[Rig]) -> None:
    rig = _open_square(rigs)  # the detection at (3, 0)
    drive = DRIVE
    # The room drive arrives; the first confirming drive cannot plan; the next one does.
    rig.skills.script["navigate"] = [drive, SkillFailure(ErrorCode.PLAN_FAILED, "no plan"), drive]
    rig.skills.script["verify"] = [
        _at(seen("fall"), 0.0, 0.0, 0.0),
        _at(seen("fall"), 3.0, 2.0, -1.5708),
    ]
    open_incident(rig)
    assert rig.outcome().outcome == "alert"
    stands = [g.params["target"] for g in rig.skills.goals("navigate") if g.params["room"] is None]
    assert len(stands) == 2
    assert math.dist(stands[0], stands[1]) >= BLOCKED_NEAR_M


def test_a_drive_stopped_by_the_budget_is_not_tried_again_elsewhere(rigs: list[Rig]) -> None:
    """Only a standpoint the way to which failed gets a second choice: a drive that ran
    out of budget sends no second confirming drive (it would fail at once)."""
    rig = _open_square(rigs)
    rig.skills.script["navigate"] = [
        DRIVE,
        SkillFailure(ErrorCode.BUDGET_EXHAUSTED, "no steps left"),
        DRIVE,
    ]
    rig.skills.script["verify"] = [_at(seen("fall"), 0.0, 0.0, 0.0)]
    open_incident(rig)
    rig.outcome()
    stands = [g for g in rig.skills.goals("navigate") if g.params["room"] is None]
    assert len(stands) == 1

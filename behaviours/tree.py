"""The whole HomeEmergency tree, in one function.

::

    HomeEmergency (parallel)
    ├── Gather: Zenoh → blackboard (pose, audio events, posterior)
    └── Tasks (priority)
        ├── Respond               while an incident is open
        │   ├── Failed            a skill died or hung → report "failed"
        │   ├── Emergency found   confirmed → alert (retried) → report "alert"
        │   ├── Could not verify  views unverifiable (VLM down) → "could not verify" alert
        │   ├── Out of steps      → report "budget_exhausted"
        │   ├── Confirm candidate turn, look again from a new viewpoint
        │   ├── All clear         every reachable room checked → report "all_clear"
        │   └── Search next room  infer room → go there in legs (drive, look, listen)
        │                         → scan 360° → mark checked
        ├── Out of steps (idle)
        ├── Deaf                  a microphone reports deaf → say so on health/tree, hold
        ├── Listen for trouble    listen → a trigger? → open an incident
        └── Idle

Recoveries are branches you can see: back off and replan on a blocked or
failed plan, skip a room that cannot be reached, retry the alert.
"""

from __future__ import annotations

import math

import py_trees
from py_trees.common import Access
from py_trees.composites import Selector, Sequence
from py_trees.decorators import FailureIsRunning, FailureIsSuccess, Retry, SuccessIsRunning

from behaviours.actions import (
    ApproachCandidate,
    InferRoom,
    Listen,
    NavigateLeg,
    QueueNewAudio,
    RaiseAlert,
    ReportDeaf,
    ReportOutcome,
    ReportRoom,
    StartIncident,
    Turn,
    VerifyView,
)
from behaviours.base import Condition, IncidentStep
from behaviours.gather import create_gather
from behaviours.settings import TreeSettings
from behaviours.state import (
    INCIDENT,
    OUTCOME,
    SENSORS_AUDIO_EVENT,
    SENSORS_HEALTH,
    Incident,
    is_new_event,
)
from interfaces.messages import AudioEvent, ErrorCode

RECOVERABLE = (ErrorCode.PLAN_FAILED, ErrorCode.BLOCKED, ErrorCode.COLLISION)


def _go_to_room(settings: TreeSettings) -> py_trees.behaviour.Behaviour:
    def can_retry(i: Incident) -> bool:
        return i.last_error_code in RECOVERABLE and i.nav_failures < settings.navigate_retries

    def count_failure(i: Incident) -> None:
        i.nav_failures += 1
        i.log(
            "recovery", action="back_off_and_replan", code=i.last_error_code, attempt=i.nav_failures
        )

    back_off = Sequence(
        "Back off and replan",
        memory=True,
        children=[
            Condition("Recoverable?", can_retry),
            IncidentStep("Count failure", count_failure),
            Turn("Back off", degrees=90.0, counts_for_scan=False),
            NavigateLeg("Replan"),
        ],
    )
    drive = Selector(
        "Drive",
        memory=True,
        children=[
            NavigateLeg("Drive leg"),
            back_off,
            ReportRoom("Skip unreachable room", "room_unreachable"),
        ],
    )
    listen_due = Sequence(
        "Listen if due",
        memory=True,
        children=[
            Condition("Due?", lambda i: not i.arrived and i.legs % settings.listen_every_legs == 0),
            Listen("Listen while searching"),
            QueueNewAudio(),
            InferRoom("Re-infer room"),
        ],
    )
    leg = Sequence(
        "Leg",
        memory=True,
        children=[
            drive,
            # Not on arrival: the scan looks next, and a look started here would be
            # cut short by "Arrived?" at the next tick, at a moment set by thread timing.
            FailureIsSuccess(
                "Look (optional)",
                Sequence(
                    "Look unless arrived",
                    memory=True,
                    children=[
                        Condition("Still driving?", lambda i: not i.arrived),
                        VerifyView("Look while driving", "navigate"),
                    ],
                ),
            ),
            FailureIsSuccess("Listen (optional)", listen_due),
        ],
    )
    return Selector(
        "Go to room",
        memory=False,
        children=[
            Condition("Arrived?", lambda i: i.arrived),
            SuccessIsRunning("Keep driving", leg),
        ],
    )


def _scan_room() -> py_trees.behaviour.Behaviour:
    turn = Turn("Turn slice")

    def count_slice(i: Incident) -> None:
        i.scan_done_deg += turn.turn_deg

    # The slice counts once its look is done: counted at the turn, "Scanned 360°?"
    # would cut the last look short at a moment set by thread timing.
    slice_ = Sequence(
        "Scan slice",
        memory=True,
        children=[
            turn,
            FailureIsSuccess("Look (optional)", VerifyView("Look around", "scan")),
            IncidentStep("Slice done", count_slice),
        ],
    )
    return Selector(
        "Scan 360°",
        memory=False,
        children=[
            Condition("Scanned 360°?", lambda i: i.scan_done_deg >= 360.0 - 1e-6),
            SuccessIsRunning("Keep scanning", slice_),
        ],
    )


def _far_from_candidate(i: Incident) -> bool:
    """Whether there is room to step closer to what the candidate view looked at."""
    if i.candidate is None:
        return False
    pose = i.candidate_pose or i.candidate.pose
    return math.dist((pose.x, pose.y), i.candidate.view_point) > 1.5


def _unverifiable(i: Incident, settings: TreeSettings) -> bool:
    """Nothing found, and the views could not be verified: too many of them, or the search
    is ending. A robot that heard trouble and cannot verify it must tell someone."""
    if i.found is not None or i.unverified == 0:
        return False
    return i.unverified >= settings.unverified_alert_views or i.all_cleared or i.budget_exhausted


def _raise_unverified(i: Incident) -> None:
    i.found = i.could_not_verify()
    i.log("could_not_verify", reasoning=i.found.reasoning)


def _respond(settings: TreeSettings) -> py_trees.behaviour.Behaviour:
    search = Sequence(
        "Search next room",
        memory=True,
        children=[
            InferRoom(),
            _go_to_room(settings),
            _scan_room(),
            ReportRoom("Mark room checked", "room_checked"),
        ],
    )
    branches = Selector(
        "Response",
        memory=False,
        children=[
            Sequence(
                "Failed",
                memory=True,
                children=[
                    Condition("Fatal error?", lambda i: i.fatal is not None),
                    ReportOutcome("Report failure", "failed"),
                ],
            ),
            Sequence(
                "Emergency found",
                memory=True,
                children=[
                    Condition("Confirmed?", lambda i: i.found is not None),
                    Retry(
                        "Retry alert", RaiseAlert(), num_failures=max(1, settings.skill_retries + 1)
                    ),
                    ReportOutcome("Report alert", "alert"),
                ],
            ),
            Sequence(
                "Could not verify",
                memory=True,
                children=[
                    Condition("Unverifiable?", lambda i: _unverifiable(i, settings)),
                    IncidentStep("Alert unverified", _raise_unverified),
                ],
            ),
            Sequence(
                "Out of steps",
                memory=True,
                children=[
                    Condition("Budget exhausted?", lambda i: i.budget_exhausted),
                    ReportOutcome("Report budget exhausted", "budget_exhausted"),
                ],
            ),
            Sequence(
                "Confirm candidate",
                memory=True,
                children=[
                    Condition("Candidate?", lambda i: i.candidate is not None and i.found is None),
                    Selector(
                        "New viewpoint",
                        memory=True,
                        children=[
                            Sequence(
                                "Closer",
                                memory=True,
                                children=[
                                    Condition("Far from it?", _far_from_candidate),
                                    ApproachCandidate(),
                                ],
                            ),
                            Turn("Turn a little", counts_for_scan=False),
                        ],
                    ),
                    VerifyView("Look again", "confirm"),
                ],
            ),
            Sequence(
                "All clear",
                memory=True,
                children=[
                    Condition("All rooms cleared?", lambda i: i.all_cleared),
                    ReportOutcome("Report all clear", "all_clear"),
                ],
            ),
            search,
        ],
    )
    return Sequence(
        "Respond",
        memory=False,
        children=[
            Condition("Incident open?", lambda i: i.active),
            FailureIsRunning("Keep responding", branches),
        ],
    )


class NewTrigger(py_trees.behaviour.Behaviour):
    """SUCCESS when an audio event newer than the last one handled is on the blackboard."""

    def __init__(self, name: str = "New trigger?") -> None:
        super().__init__(name)
        self.bb = self.attach_blackboard_client(name=name)
        self.bb.register_key(key=SENSORS_AUDIO_EVENT, access=Access.READ)
        self.bb.register_key(key=INCIDENT, access=Access.READ)

    def update(self) -> py_trees.common.Status:
        try:
            event: AudioEvent = self.bb.get(SENSORS_AUDIO_EVENT)
        except KeyError:
            return py_trees.common.Status.FAILURE
        incident: Incident = self.bb.get(INCIDENT)
        if event is None or not is_new_event(event, incident):
            return py_trees.common.Status.FAILURE
        return py_trees.common.Status.SUCCESS


class Deaf(py_trees.behaviour.Behaviour):
    """SUCCESS while a microphone reports itself deaf (or dead)."""

    def __init__(self, name: str = "Microphone deaf?") -> None:
        super().__init__(name)
        self.bb = self.attach_blackboard_client(name=name)
        self.bb.register_key(key=SENSORS_HEALTH, access=Access.READ)

    def update(self) -> py_trees.common.Status:
        try:
            health = self.bb.get(SENSORS_HEALTH)
        except KeyError:
            return py_trees.common.Status.FAILURE
        # Only hearing counts: a dead camera or base is reported, but the robot still listens.
        deaf = any(
            h.state == "deaf" or (h.state == "dead" and h.component.startswith("microphone"))
            for h in health.values()
            if h.component != "tree"
        )
        return py_trees.common.Status.SUCCESS if deaf else py_trees.common.Status.FAILURE


def create_root(settings: TreeSettings | None = None) -> py_trees.behaviour.Behaviour:
    """Build the tree (no middleware needed: connect it with ``setup(context=...)``)."""
    settings = settings or TreeSettings()
    tasks = Selector(
        "Tasks",
        memory=False,
        children=[
            _respond(settings),
            Sequence(
                "Out of steps (idle)",
                memory=True,
                children=[
                    Condition(
                        "Budget exhausted, unreported?",
                        lambda i: i.budget_exhausted and not i.active and not i.reported,
                    ),
                    ReportOutcome("Report budget exhausted (idle)", "budget_exhausted"),
                ],
            ),
            Sequence("Deaf", memory=False, children=[Deaf(), ReportDeaf()]),
            Sequence(
                "Listen for trouble",
                memory=True,
                children=[Listen("Listen"), NewTrigger(), StartIncident()],
            ),
            py_trees.behaviours.Running("Idle"),
        ],
    )
    root = py_trees.composites.Parallel(
        "HomeEmergency",
        policy=py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=False),
        children=[create_gather(), tasks],
    )
    return root


def init_blackboard() -> None:
    """The blackboard a fresh tree starts from."""
    client = py_trees.blackboard.Client(name="init")
    client.register_key(key=INCIDENT, access=Access.WRITE)
    client.register_key(key=OUTCOME, access=Access.WRITE)
    client.set(INCIDENT, Incident())
    client.set(OUTCOME, None)

"""The whole HomeEmergency tree, in one function.

::

    HomeEmergency (parallel)
    ├── Gather: Zenoh → blackboard (pose, health, liveliness of the components)
    ├── Report health: health/tree says what is wrong (cannot hear, a component gone,
    │                  waiting for one), and when it is over
    └── Tasks (priority)
        ├── Respond                while an incident is open
        │   ├── Component down     a skill, the world model or the backend went away:
        │   │                      wait for it (tree.component_wait_s), then go on
        │   ├── Failed             a skill or the world model hung, or never came back → "failed"
        │   ├── World model new    it restarted (or the tree did): tell it the incident
        │   ├── Emergency found    confirmed → alert (retried) → "alert"
        │   ├── Could not verify   views unverifiable (VLM down) → "could not verify" alert
        │   ├── Out of steps       → "budget_exhausted"
        │   ├── Confirm candidate  step closer or turn a little, look again
        │   └── Search next room   infer room, then one of:
        │       ├── All clear              nothing left to search → "all_clear"
        │       ├── Check room             go there in legs (drive, look, listen;
        │       │                          back off and replan; new audio re-infers)
        │       │                          → scan (360°, or only what is unseen)
        │       │                          → mark checked
        │       └── Skip unreachable room  no way in, or the drive gave up → mark it
        ├── Out of steps (idle)
        ├── Cannot hear            microphone deaf, perception or backend gone → hold
        ├── Listen for trouble     listen → a new sound? → open an incident
        └── Idle

Every decision is a branch here: a look's verdict is weighed by "Weigh the
view" (agreeing view, new or replaced candidate, candidate rejected), a view
that could not be verified by "Unverified view", a failed drive by "Back off
and replan" (chosen by the navigate skill's error code), the alert by a Retry
decorator. ``home-emergency tree`` prints it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from typing import Any

import py_trees
from py_trees.common import Access
from py_trees.composites import Selector, Sequence
from py_trees.decorators import FailureIsRunning, FailureIsSuccess, Retry, SuccessIsRunning

from behaviours.actions import (
    ApproachCandidate,
    FaceCandidate,
    FindUnverified,
    GoToNextView,
    HearSound,
    HoldDeaf,
    InferRoom,
    Listen,
    NavigateLeg,
    NoteUnverified,
    PlanScan,
    RaiseAlert,
    ReportHealth,
    ReportOutcome,
    ReportRoom,
    ReportView,
    RetellWorld,
    StartIncident,
    Turn,
    VerifyView,
    WaitForComponent,
    Weigh,
    agrees,
    cannot_hear,
    confirm_candidate,
    confirmed,
    facing_candidate,
    far_from_candidate,
    new_sound,
    positive,
    rejected,
    saw_nothing,
    searched_nothing,
    start_candidate,
    unverifiable,
    weigh_look,
)
from behaviours.base import Condition, Step
from behaviours.gather import create_gather
from behaviours.settings import TreeSettings
from behaviours.state import (
    CANDIDATE,
    HEARD,
    OUTCOME,
    POSE_KEYS,
    REPORT,
    SEARCH,
    SENSORS_ALIVE,
    SENSORS_AUDIO_EVENT,
    SENSORS_GENERATIONS,
    SENSORS_HEALTH,
    TIMELINE,
    TRIGGER,
    VIEW,
    Report,
    Search,
    Timeline,
    latest_pose,
    skill_code_key,
)
from interfaces.messages import ErrorCode
from world_model.confirmation import ConfirmationPolicy

# Navigation errors that backing off and planning again can cure.
RECOVERABLE = (ErrorCode.PLAN_FAILED, ErrorCode.BLOCKED, ErrorCode.COLLISION)


def _weigh_view(context_label: str, policy: ConfirmationPolicy) -> py_trees.behaviour.Behaviour:
    """What a verdict means for the candidate: only agreeing views confirm each other."""
    if policy.sequential:
        return _weigh_sequential(context_label, policy)
    branches: list[py_trees.behaviour.Behaviour] = [
        Sequence(
            "Agreeing view",
            memory=True,
            children=[
                Condition(
                    "Agrees with the candidate?",
                    lambda v, c: agrees(v, c, policy),
                    VIEW,
                    CANDIDATE,
                ),
                Weigh("Count the confirmation", confirm_candidate),
            ],
        ),
        Sequence(
            "New candidate",
            memory=True,
            children=[
                Condition("Positive?", positive, VIEW),
                # A first sighting, or one that disagrees with the candidate (flames
                # where a fallen person was seen): it replaces the candidate.
                Weigh(
                    "Take it as the candidate",
                    # "Positive?" ran first: there is a view.
                    lambda c, v: start_candidate(v, policy) if v is not None else c,
                    note=lambda c: (
                        None
                        if c is None
                        else {
                            "kind": "candidate_replaced",
                            "reasoning": c.view.reasoning,
                        }
                    ),
                ),
            ],
        ),
    ]
    if context_label == "confirm":
        branches.append(
            Sequence(
                "Candidate rejected",
                memory=True,
                children=[
                    Condition("Candidate not seen again?", lambda c: c is not None, CANDIDATE),
                    Weigh(
                        "Drop the candidate",
                        lambda c, v: None,
                        note=lambda c: (
                            None
                            if c is None
                            else {
                                "kind": "candidate_rejected",
                                "reasoning": c.view.reasoning,
                            }
                        ),
                    ),
                ],
            )
        )
    branches.append(py_trees.behaviours.Success("Nothing to weigh"))
    return Selector("Weigh the view", memory=False, children=branches)


def _weigh_sequential(
    context_label: str, policy: ConfirmationPolicy
) -> py_trees.behaviour.Behaviour:
    """What a verdict means under the sequential test: a first "yes" is a candidate; a look
    at a candidate moves its evidence (accept, reject or look again)."""
    branches: list[py_trees.behaviour.Behaviour] = [
        Sequence(
            "New candidate",
            memory=True,
            children=[
                Condition(
                    "First positive?", lambda v, c: c is None and positive(v), VIEW, CANDIDATE
                ),
                Weigh(
                    "Take it as the candidate",
                    lambda c, v: start_candidate(v, policy) if v is not None else c,
                ),
            ],
        ),
    ]
    if context_label == "confirm":
        branches += [
            Sequence(
                "Candidate rejected",
                memory=True,
                children=[
                    Condition(
                        "Test rejects it?", lambda v, c: rejected(v, c, policy), VIEW, CANDIDATE
                    ),
                    Weigh(
                        "Drop the candidate",
                        lambda c, v: None,
                        note=lambda c: (
                            None
                            if c is None
                            else {"kind": "candidate_rejected", "reasoning": c.view.reasoning}
                        ),
                    ),
                ],
            ),
            Sequence(
                "Weigh the look",
                memory=True,
                children=[
                    Condition("Candidate?", lambda c: c is not None, CANDIDATE),
                    Weigh("Add it to the evidence", lambda c, v: weigh_look(c, v, policy)),
                ],
            ),
        ]
    branches.append(py_trees.behaviours.Success("Nothing to weigh"))
    return Selector("Weigh the view", memory=False, children=branches)


def _look(
    name: str, context_label: str, policy: ConfirmationPolicy
) -> py_trees.behaviour.Behaviour:
    """Verify the current view and weigh the verdict; a view that could not be verified
    is counted (never taken as "no"), and a candidate that cannot be confirmed is dropped."""
    unverified: list[py_trees.behaviour.Behaviour] = [
        Condition(
            "Could not verify?",
            lambda code: code == ErrorCode.VERIFY_UNAVAILABLE,
            skill_code_key("verify"),
        ),
        NoteUnverified("Count it unverified", context_label),
    ]
    if context_label == "confirm":
        unverified.append(Step("Drop the unconfirmable candidate", CANDIDATE, lambda c: None))
    return Selector(
        name,
        memory=True,
        children=[
            Sequence(
                "Verdict",
                memory=True,
                children=[
                    VerifyView(f"Verify ({context_label})", context_label),
                    _weigh_view(context_label, policy),
                ],
            ),
            Sequence("Unverified view", memory=True, children=unverified),
        ],
    )


def _look_and_note(
    name: str, context_label: str, policy: ConfirmationPolicy
) -> py_trees.behaviour.Behaviour:
    """A search look; one that saw nothing tells the world model what it had in view."""
    note = Sequence(
        "Note an empty view",
        memory=True,
        children=[
            Condition(
                "Saw nothing the world model tracks?",
                lambda view, search: saw_nothing(view) and search.tracks_views,
                VIEW,
                SEARCH,
            ),
            ReportView(),
        ],
    )
    return Sequence(
        name,
        memory=True,
        children=[
            _look(f"{name} (verify)", context_label, policy),
            FailureIsSuccess("Note (optional)", note),
        ],
    )


def _go_to_room(settings: TreeSettings, policy: ConfirmationPolicy) -> py_trees.behaviour.Behaviour:
    back_off = Sequence(
        "Back off and replan",
        memory=True,
        children=[
            Condition(
                "Would backing off help?",
                lambda code, s: code in RECOVERABLE and s.nav_failures < settings.navigate_retries,
                skill_code_key("navigate"),
                SEARCH,
            ),
            Step(
                "Count the failure",
                SEARCH,
                lambda s: replace(s, nav_failures=s.nav_failures + 1),
                note=lambda s, code: {
                    "kind": "recovery",
                    "action": "back_off_and_replan",
                    "code": code,
                    "attempt": s.nav_failures + 1,
                },
                also=(skill_code_key("navigate"),),
            ),
            Turn("Back off", degrees=90.0, counts_for_scan=False),
            NavigateLeg("Replan"),
        ],
    )
    drive = Selector("Drive", memory=True, children=[NavigateLeg("Drive leg"), back_off])
    new_audio = Sequence(
        "New audio re-infers",
        memory=True,
        children=[
            Condition("Heard something new?", new_sound, SENSORS_AUDIO_EVENT, HEARD),
            HearSound(),
            InferRoom("Re-infer room", retarget_only=True),
        ],
    )
    listen_due = Sequence(
        "Listen if due",
        memory=True,
        children=[
            Condition(
                "Due?",
                lambda s: not s.arrived and s.legs % settings.listen_every_legs == 0,
                SEARCH,
            ),
            Listen("Listen while searching"),
            new_audio,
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
                        Condition("Still driving?", lambda s: not s.arrived, SEARCH),
                        _look_and_note("Look while driving", "navigate", policy),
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
            Condition("Arrived?", lambda s: s.arrived, SEARCH),
            SuccessIsRunning("Keep driving", leg),
        ],
    )


def _scan_room(policy: ConfirmationPolicy) -> py_trees.behaviour.Behaviour:
    turn = Turn("Turn slice")
    # The slice counts once its look is done: counted at the turn, "Scanned 360°?"
    # would cut the last look short at a moment set by thread timing.
    slice_ = Sequence(
        "Scan slice",
        memory=True,
        children=[
            turn,
            FailureIsSuccess("Look (optional)", _look_and_note("Look around", "scan", policy)),
            Step(
                "Slice done",
                SEARCH,
                lambda s: replace(s, scan_done_deg=s.scan_done_deg + turn.turn_deg),
            ),
        ],
    )
    scan = Selector(
        "Scan around",
        memory=False,
        children=[
            Condition(
                "Scanned enough?", lambda s: s.scan_done_deg >= s.scan_goal_deg - 1e-6, SEARCH
            ),
            SuccessIsRunning("Keep scanning", slice_),
        ],
    )
    # A full turn, or (partial_scan) only the headings showing floor not yet seen.
    plan = Selector(
        "Scan planned",
        memory=False,
        children=[
            Condition("Planned?", lambda s: s.scan_planned, SEARCH),
            FailureIsSuccess("Plan (optional)", PlanScan()),
        ],
    )
    return Sequence("Scan the room", memory=True, children=[plan, scan])


def _search(settings: TreeSettings, policy: ConfirmationPolicy) -> py_trees.behaviour.Behaviour:
    check = Sequence(
        "Check room",
        memory=True,
        children=[
            Condition("Way in?", lambda s: s.target is not None and not s.no_way_in, SEARCH),
            _go_to_room(settings, policy),
            _scan_room(policy),
            ReportRoom("Mark room checked", "room_checked"),
        ],
    )
    skip = Sequence(
        "Skip unreachable room",
        memory=True,
        children=[
            # Not after a fault, an outage or an exhausted budget: those end the
            # incident, or hold it, instead.
            Condition(
                "Nothing else wrong?",
                lambda r, s: (
                    r.fault is None
                    and r.down is None
                    and not r.budget_exhausted
                    and s.target_room is not None
                ),
                REPORT,
                SEARCH,
            ),
            ReportRoom("Mark room unreachable", "room_unreachable"),
        ],
    )
    all_clear = Sequence(
        "All clear",
        memory=True,
        children=[
            Condition("All rooms cleared?", lambda s: s.all_cleared, SEARCH),
            # Views left unverified, or no room reached at all: "Could not verify"
            # tells someone instead.
            Condition("Every view verified?", lambda r: r.unverified == 0, REPORT),
            Condition("Any room searched?", lambda s: not searched_nothing(s), SEARCH),
            ReportOutcome("Report all clear", "all_clear"),
        ],
    )
    return Sequence(
        "Search next room",
        memory=True,
        children=[
            InferRoom(),
            Selector("Act on the choice", memory=True, children=[all_clear, check, skip]),
        ],
    )


def _new_viewpoint(policy: ConfirmationPolicy) -> py_trees.behaviour.Behaviour:
    """The move before a confirming look: ``count`` steps closer while far, else turns a
    little; ``sequential`` drives to the standpoint that tells most and faces the
    detection (a standpoint the way to which failed is avoided by a second choice; a
    drive stopped by the budget or an outage gets none; a second drive that fails still
    looks, from where it got to)."""
    if policy.sequential:
        return Sequence(
            "New viewpoint",
            memory=True,
            children=[
                Selector(
                    "Stand where it tells most",
                    memory=True,
                    children=[
                        GoToNextView(policy),
                        GoToNextView(policy, "Go to another view", instead=True),
                        py_trees.behaviours.Success("Look from here"),
                    ],
                ),
                Selector(
                    "Face it",
                    memory=True,
                    children=[
                        Condition(
                            "Facing it?",
                            lambda done, p, c: facing_candidate(
                                latest_pose(done, p), c, policy, policy.turn_deg
                            ),
                            *POSE_KEYS,
                            CANDIDATE,
                        ),
                        FaceCandidate(policy),
                        py_trees.behaviours.Success("Look anyway"),
                    ],
                ),
            ],
        )
    return Selector(
        "New viewpoint",
        memory=True,
        children=[
            Sequence(
                "Closer",
                memory=True,
                children=[
                    Condition(
                        "Far from it?",
                        lambda c: far_from_candidate(c, policy),
                        CANDIDATE,
                    ),
                    ApproachCandidate(policy),
                ],
            ),
            Turn("Turn a little", counts_for_scan=False),
        ],
    )


def _respond(settings: TreeSettings) -> py_trees.behaviour.Behaviour:
    # Every confirmation decision below goes through the policy the baselines use.
    policy = settings.confirmation
    branches = Selector(
        "Response",
        memory=False,
        children=[
            Sequence(
                "Component down",
                memory=True,
                children=[
                    Condition("A component gone?", lambda r: r.down is not None, REPORT),
                    WaitForComponent(),
                ],
            ),
            Sequence(
                "Failed",
                memory=True,
                children=[
                    Condition("Fatal error?", lambda r: r.fault is not None, REPORT),
                    ReportOutcome("Report failure", "failed"),
                ],
            ),
            Sequence(
                "World model new to it",
                memory=True,
                children=[
                    Condition(
                        "World model restarted?",
                        lambda g, s: (g or {}).get("world_model", 0) > s.world_generation,
                        SENSORS_GENERATIONS,
                        SEARCH,
                    ),
                    RetellWorld(),
                ],
            ),
            Sequence(
                "Emergency found",
                memory=True,
                children=[
                    Condition("Confirmed?", lambda c: confirmed(c, policy), CANDIDATE),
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
                    Condition(
                        "Unverifiable?",
                        lambda r, s, c: unverifiable(
                            r, s, c, policy, settings.unverified_alert_views
                        ),
                        REPORT,
                        SEARCH,
                        CANDIDATE,
                    ),
                    FindUnverified(),
                    Retry(
                        "Retry unverified alert",
                        RaiseAlert("Raise could-not-verify alert", unverified=True),
                        num_failures=max(1, settings.skill_retries + 1),
                    ),
                    ReportOutcome("Report unverified alert", "alert", unverified=True),
                ],
            ),
            Sequence(
                "Out of steps",
                memory=True,
                children=[
                    Condition("Budget exhausted?", lambda r: r.budget_exhausted, REPORT),
                    ReportOutcome("Report budget exhausted", "budget_exhausted"),
                ],
            ),
            Sequence(
                "Confirm candidate",
                memory=True,
                children=[
                    Condition(
                        "Candidate?",
                        lambda c: c is not None and not confirmed(c, policy),
                        CANDIDATE,
                    ),
                    _new_viewpoint(policy),
                    _look("Look again", "confirm", policy),
                ],
            ),
            _search(settings, policy),
        ],
    )
    return Sequence(
        "Respond",
        memory=False,
        children=[
            Condition("Incident open?", lambda t: t is not None, TRIGGER),
            FailureIsRunning("Keep responding", branches),
        ],
    )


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
                        lambda r, t: r.budget_exhausted and t is None and not r.reported,
                        REPORT,
                        TRIGGER,
                    ),
                    ReportOutcome("Report budget exhausted (idle)", "budget_exhausted"),
                ],
            ),
            Sequence(
                "Cannot hear",
                memory=False,
                children=[
                    Condition(
                        "Deaf, or perception or backend gone?",
                        lambda h, a: bool(cannot_hear(h, a)),
                        SENSORS_HEALTH,
                        SENSORS_ALIVE,
                    ),
                    HoldDeaf(),
                ],
            ),
            Sequence(
                "Listen for trouble",
                memory=True,
                children=[
                    Listen("Listen"),
                    Condition("New trigger?", new_sound, SENSORS_AUDIO_EVENT, HEARD),
                    StartIncident(),
                ],
            ),
            py_trees.behaviours.Running("Idle"),
        ],
    )
    return Root(
        "HomeEmergency",
        policy=py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=False),
        # Health before the tasks: the runner reads the last child's tip to tell whether
        # the tree waits on the world.
        children=[create_gather(), ReportHealth(), tasks],
    )


class Root(py_trees.composites.Parallel):
    """The root parallel; its walk of the whole tree is cached.

    ``BehaviourTree.tick`` walks every node after each tick (for visitors that
    want the full tree); recursing through ~150 nodes cost 0.3 ms a tick, as
    much as a tick's own work. The tree's shape below the root's children is fixed once
    ``create_root`` built it; a change of the root's own children redoes the walk.
    """

    _flat: list[py_trees.behaviour.Behaviour] = []
    _flat_of: tuple[py_trees.behaviour.Behaviour, ...] | None = None

    def iterate(self, direct_descendants: bool = False) -> Iterator[py_trees.behaviour.Behaviour]:
        if direct_descendants:
            yield from super().iterate(direct_descendants=True)
            return
        children = tuple(self.children)
        if children != self._flat_of:
            self._flat = list(super().iterate())
            self._flat_of = children
        yield from self._flat


def init_blackboard() -> None:
    """The blackboard a fresh tree starts from (no incident open)."""
    client = py_trees.blackboard.Client(name="init")
    initial: dict[str, Any] = {
        TRIGGER: None,
        SEARCH: Search(),
        CANDIDATE: None,
        VIEW: None,
        REPORT: Report(),
        OUTCOME: None,
        TIMELINE: Timeline(),
        HEARD: None,
    }
    for key, value in initial.items():
        client.register_key(key=key, access=Access.WRITE)
        client.set(key, value)

"""The blackboard: its namespaces and the small typed records behaviours share.

``/sensors`` holds what the middleware said (written by the gather branch and,
for the audio event, by the listen client only); ``/skills`` the typed error
code of each skill's last goal (the Nav2 way: recoveries branch on it);
``/incident`` the response under way, split into records that each change for
one reason:

- ``/incident/trigger``: the sound that opened the incident (None when idle);
- ``/incident/search``: the room being searched and the progress there;
- ``/incident/candidate``: a positive view waiting for confirmation;
- ``/incident/report``: what the outcome will say (counts, the fault, the alert id),
  and the component the response waits for (an outage);
- ``/incident/outcome`` and ``/incident/timeline``: what happened, for people.

Records are frozen: a behaviour writes a new record with ``dataclasses.replace``,
so the blackboard's activity stream shows who changed what, and a reader of
``home-emergency tree`` sees which behaviour may write which record.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import pydantic

from interfaces.messages import AudioEvent, EmergencyClass, Point, Pose, VerifyResult
from world_model.confirmation import Evidence

# /sensors: middleware data, copied once per tick
SENSORS_POSE = "/sensors/pose"
# The pose the latest finished skill goal reported (None if it reported none): exact
# between goals, where the subscription's copy may still be a step behind.
SKILL_POSE = "/skills/pose"
POSE_KEYS = (SKILL_POSE, SENSORS_POSE)


def latest_pose(skill_pose: Pose | None, sensors_pose: Pose | None) -> Pose | None:
    """The pose between goals, from the records ``POSE_KEYS`` names, in that order."""
    return skill_pose or sensors_pose


SENSORS_AUDIO_EVENT = "/sensors/audio_event"
SENSORS_HEALTH = "/sensors/health"
SENSORS_ALIVE = "/sensors/alive"
SENSORS_GENERATIONS = "/sensors/generations"  # how often each component's token appeared
VIEW = "/incident/view"  # the latest verify verdict, weighed by the look's branches

# /incident: the response under way
TRIGGER = "/incident/trigger"
SEARCH = "/incident/search"
CANDIDATE = "/incident/candidate"
REPORT = "/incident/report"
OUTCOME = "/incident/outcome"
TIMELINE = "/incident/timeline"
# The last audio event the tree acted on, as ``event_id``: kept across incidents,
# so a sound is never handled twice.
HEARD = "/incident/heard"

EventId = tuple[str, int]


def event_id(event: AudioEvent) -> EventId:
    """What names an audio event: (epoch, seq). Compared by identity, not by order: a
    restarted publisher counts from 0 in a new epoch, and one forged huge seq must not
    make every later real event look old."""
    return (event.epoch, event.seq)


def skill_code_key(skill: str) -> str:
    """The typed error code of ``skill``'s last finished goal (``OK`` on success)."""
    return f"/skills/{skill}/code"


@dataclass(frozen=True)
class Trigger:
    """The sound that opened the open incident."""

    event: AudioEvent
    emergency_class: EmergencyClass


@dataclass(frozen=True)
class Search:
    """The search: the target room and how far its check has got."""

    target_room: str | None = None
    target: tuple[float, float] | None = None
    # The world model's choice says the target room cannot be entered from here.
    no_way_in: bool = False
    # Every room is checked or unreachable (the world model has nothing left to search).
    all_cleared: bool = False
    arrived: bool = False
    scan_done_deg: float = 0.0
    # How far the scan of the target room turns (the world model's plan on arrival).
    scan_goal_deg: float = 360.0
    scan_planned: bool = False
    legs: int = 0
    nav_failures: int = 0
    # The newest audio event the last inference included (its posterior is logged once).
    inferred: EventId | None = None
    rooms_checked: tuple[str, ...] = ()
    rooms_skipped: tuple[str, ...] = ()
    # The world model told about this incident, by its token's generation: a later one
    # (it restarted, or the tree did) is told again. Not kept on disk.
    world_generation: int = 0
    # The world model's last answer says it uses the empty looks' views (see ReportView).
    tracks_views: bool = True

    def next_room(self, room: str | None, target: tuple[float, float] | None) -> Search:
        """The same search, aimed at a new room with nothing done there yet."""
        return Search(
            target_room=room,
            target=target,
            legs=self.legs,
            inferred=self.inferred,
            rooms_checked=self.rooms_checked,
            rooms_skipped=self.rooms_skipped,
            world_generation=self.world_generation,
            tracks_views=self.tracks_views,
        )


@dataclass(frozen=True)
class Candidate:
    """A positive verdict waiting for confirmation from other viewpoints."""

    view: VerifyResult  # the clearest positive verify result so far
    confirmations: int = 1
    last_pose: Pose | None = None  # where the latest agreeing view was taken
    # The sequential test's evidence (tree.confirm_mode "sequential"); None in "count"
    # mode, and after a restart (it starts again from the kept view).
    evidence: Evidence | None = None

    @property
    def emergency_class(self) -> EmergencyClass | None:
        return self.view.emergency_class


class CouldNotVerify(pydantic.BaseModel):
    """The finding of an incident whose views could not be verified: an alert of its own
    (``Alert.kind == "could_not_verify"``), with the best unverified view's image."""

    model_config = pydantic.ConfigDict(frozen=True, extra="forbid")

    emergency_class: EmergencyClass | None
    view_room: str
    view_point: Point
    reasoning: str  # what the alert says: what was heard, where, and that it is unverified
    why: str  # why it could not be verified (the verifier's failure)
    image_jpeg_b64: str = ""
    confidence: float = 0.0
    kind: Literal["could_not_verify"] = "could_not_verify"


@dataclass(frozen=True)
class Fault:
    """A skill error the response cannot go on from."""

    skill: str
    code: str
    message: str


@dataclass(frozen=True)
class Outage:
    """A component the response needs went away (its liveliness token went): the
    response waits for it to come back rather than ending the incident.

    ``generation``: how often its token had appeared when the failed goal or query
    started; it is back once the token appears again (a later generation).
    """

    component: str
    code: str
    message: str
    since: float  # wall time (time.time()) the outage was noticed
    generation: int


@dataclass(frozen=True)
class Report:
    """What the outcome will say."""

    verify_calls: int = 0
    unverified: int = 0
    # The best view that could not be verified (with its image), for a "could not verify" alert.
    unverified_view: VerifyResult | None = None
    # A "could not verify" finding: the robot heard trouble and cannot verify it.
    finding: CouldNotVerify | None = None
    fault: Fault | None = None  # the first fatal skill error
    down: Outage | None = None  # waiting for a component to come back (not kept on disk)
    budget_exhausted: bool = False
    alert_id: str = ""
    reported: bool = False


@dataclass
class Timeline:
    """The incident's account for people (the demo prints it); append-only."""

    entries: list[dict[str, Any]] = field(default_factory=list)

    def log(self, kind: str, **data: Any) -> None:
        self.entries.append({"kind": kind, **data})


@dataclass(frozen=True)
class IncidentView:
    """Every incident record at once, for the runner, the demo and tests."""

    trigger: Trigger | None
    search: Search
    candidate: Candidate | None
    report: Report
    timeline: list[dict[str, Any]]
    pose: Pose | None = None

    @property
    def active(self) -> bool:
        return self.trigger is not None

"""Leaves of the response: skill clients, world-model queries, and the outcome."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import zenoh
from py_trees.common import Status

from behaviours.base import GONE_CODES, RecordBehaviour, SkillAction
from behaviours.context import Liveliness, TreeContext
from behaviours.state import (
    CANDIDATE,
    HEARD,
    OUTCOME,
    POSE_KEYS,
    REPORT,
    SEARCH,
    SENSORS_ALIVE,
    SENSORS_AUDIO_EVENT,
    SENSORS_HEALTH,
    SENSORS_POSE,
    TIMELINE,
    TRIGGER,
    VIEW,
    Candidate,
    CouldNotVerify,
    Fault,
    Outage,
    Report,
    Search,
    Timeline,
    Trigger,
    event_id,
    skill_code_key,
)
from interfaces.angles import wrap
from interfaces.keys import Keys
from interfaces.messages import (
    ALERT,
    LISTEN,
    NAVIGATE,
    SCAN,
    VERIFY,
    AlertGoal,
    AlertResult,
    AudioEvent,
    ErrorCode,
    Health,
    ListenGoal,
    ListenResult,
    NavigateGoal,
    NavigateResult,
    Observation,
    Outcome,
    Point,
    Pose,
    Posterior,
    ScanGoal,
    ScanResult,
    SchemaError,
    SkillResult,
    VerifyGoal,
    VerifyResult,
    WorldRequest,
    decode,
)
from interfaces.session import JSON, on_zenoh_thread, payload_bytes
from interfaces.validation import clip
from world_model.confirmation import ACCEPT, REJECT, ConfirmationPolicy, Evidence

log = logging.getLogger(__name__)


class Listen(SkillAction[ListenGoal, ListenResult]):
    """Collect audio; a triggering event goes to ``/sensors/audio_event`` (its only route)."""

    skill = LISTEN

    def __init__(self, name: str = "Listen") -> None:
        super().__init__(name, writes=(SENSORS_AUDIO_EVENT,))

    def goal(self) -> ListenGoal:
        return ListenGoal()

    def on_success(self, data: ListenResult) -> Status:
        # The result was validated on decode: the event is a bounded AudioEvent.
        if data.event is not None:
            self.set(SENSORS_AUDIO_EVENT, data.event)
        return Status.SUCCESS

    def on_failure(self, result: SkillResult[ListenResult]) -> Status:
        if result.code in (*GONE_CODES, ErrorCode.BACKEND_ERROR):
            # Not the response's fault or outage: idle, "Cannot hear" holds the tree;
            # searching, the robot goes on looking without listening.
            self.feedback_message = f"{result.code}: {result.message}"
            return Status.FAILURE
        return super().on_failure(result)


class NavigateLeg(SkillAction[NavigateGoal, NavigateResult]):
    """Drive towards the search's target for at most one leg of steps."""

    skill = NAVIGATE

    def __init__(self, name: str = "NavigateLeg") -> None:
        super().__init__(name, writes=(SEARCH,))
        self.leg_steps = 12

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self.leg_steps = kwargs["context"].settings.leg_steps

    def goal(self) -> NavigateGoal:
        search: Search = self.get(SEARCH)
        assert search.target is not None, "NavigateLeg needs a target (Infer room runs first)"
        return NavigateGoal(target=search.target, room=search.target_room, max_steps=self.leg_steps)

    def on_success(self, data: NavigateResult) -> Status:
        search: Search = self.get(SEARCH)
        arrived = data.arrived
        self.set(
            SEARCH,
            replace(
                search, legs=search.legs + 1, nav_failures=0, arrived=search.arrived or arrived
            ),
        )
        if arrived:
            self.log("arrived", room=search.target_room, pose=data.pose.model_dump(mode="json"))
        return Status.SUCCESS


def _candidate_points(cand: Candidate) -> tuple[Pose, Point]:
    """Where the latest agreeing view was taken, and the point the clearest one looked at."""
    return cand.last_pose or cand.view.pose, cand.view.view_point


def far_from_candidate(cand: Candidate | None, policy: ConfirmationPolicy) -> bool:
    """Whether there is room to step closer to what the candidate view looked at."""
    if cand is None:
        return False
    pose, point = _candidate_points(cand)
    return policy.should_approach((pose.x, pose.y), point)


class ApproachCandidate(SkillAction[NavigateGoal, NavigateResult]):
    """Drive a few steps towards what looked like an emergency: the next look is from a
    genuinely different viewpoint (and closer, so a real emergency is clearer)."""

    skill = NAVIGATE

    def __init__(self, policy: ConfirmationPolicy, name: str = "Approach", steps: int = 4) -> None:
        super().__init__(name, reads=(CANDIDATE,))
        self.policy = policy
        self.steps = steps

    def goal(self) -> NavigateGoal:
        # Straight ahead, where the camera was looking, stopping short of what it
        # looked at (a person on the floor is not an obstacle on the map).
        cand: Candidate | None = self.get_or(CANDIDATE)
        assert cand is not None, "Approach needs a candidate"
        pose, point = _candidate_points(cand)
        x, y, yaw = pose.x, pose.y, pose.yaw
        ahead = self.policy.approach_distance((x, y), point)
        return NavigateGoal(
            target=(x + ahead * math.cos(yaw), y + ahead * math.sin(yaw)), max_steps=self.steps
        )


class Turn(SkillAction[ScanGoal, ScanResult]):
    """Turn on the spot (the scan skill): a slice of a 360° scan, or a confirming look."""

    skill = SCAN

    def __init__(
        self,
        name: str,
        degrees: float | None = None,
        direction: str = "left",
        counts_for_scan: bool = True,
    ) -> None:
        super().__init__(name)
        self.degrees = degrees
        self.direction = direction
        self.counts_for_scan = counts_for_scan
        self._deg = degrees or 45.0

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        settings = kwargs["context"].settings
        if self.degrees is None:
            confirming = settings.confirmation.turn_deg
            self._deg = settings.scan_leg_deg if self.counts_for_scan else confirming

    def goal(self) -> ScanGoal:
        return ScanGoal(degrees=self._deg, direction=self.direction)  # type: ignore[arg-type]

    @property
    def turn_deg(self) -> float:
        return self._deg


class VerifyView(SkillAction[VerifyGoal, VerifyResult]):
    """Ask the verifier about the current view; the verdict goes to ``/incident/view``.

    What the verdict means (a new candidate, a confirmation, a rejection) is
    decided by the branches after it (see ``behaviours.tree``), not here.
    """

    skill = VERIFY

    def __init__(self, name: str, context_label: str) -> None:
        super().__init__(name, writes=(VIEW,))
        self.context_label = context_label

    def goal(self) -> VerifyGoal:
        return VerifyGoal(context=self.context_label)

    def on_success(self, data: VerifyResult) -> Status:
        report: Report = self.get(REPORT)
        self.set(REPORT, replace(report, verify_calls=report.verify_calls + 1))
        self.log(
            "verify",
            context=self.context_label,
            outcome=data.outcome,
            reasoning=data.reasoning,
            pose=data.pose.model_dump(mode="json"),
        )
        self.set(VIEW, data)
        return Status.SUCCESS

    def on_failure(self, result: SkillResult[VerifyResult]) -> Status:
        if result.code == ErrorCode.VERIFY_UNAVAILABLE:
            # Not a skill fault: the "Unverified view" branch counts it (the view's
            # image, the partial result, is kept for a "could not verify" alert).
            self.feedback_message = f"{result.code}: {result.message}"
            view = (
                result.data.model_copy(
                    update={"outcome": "unverified", "reasoning": clip(result.message)}
                )
                if result.data is not None
                else None
            )
            self.set(VIEW, view)
            return Status.FAILURE
        return super().on_failure(result)


class NoteUnverified(RecordBehaviour):
    """Count a view that could not be verified (never a "no"), keeping the best one to
    show a person: the latest with an image looking into the room being searched."""

    def __init__(self, name: str, context_label: str) -> None:
        super().__init__(name, reads=(VIEW, SEARCH), writes=(REPORT,), logs=True)
        self.context_label = context_label

    def update(self) -> Status:
        report: Report = self.get(REPORT)
        view: VerifyResult | None = self.get_or(VIEW)
        room = self.get(SEARCH).target_room
        best = report.unverified_view
        better = view is not None and (
            best is None
            or (
                bool(view.image_jpeg_b64)
                and (not best.image_jpeg_b64 or view.view_room == room or best.view_room != room)
            )
        )
        self.set(
            REPORT,
            replace(
                report,
                unverified=report.unverified + 1,
                unverified_view=view if better else best,
            ),
        )
        message = view.reasoning if view is not None else ""
        self.log("unverified", context=self.context_label, message=message)
        return Status.SUCCESS


def confirmed(cand: Candidate | None, policy: ConfirmationPolicy) -> bool:
    """Whether the candidate has the agreeing views the policy asks for (``count``), or
    the sequential test accepted it (``sequential``)."""
    if cand is None:
        return False
    if policy.sequential:
        return cand.evidence is not None and policy.decide(cand.evidence) == ACCEPT
    return policy.confirmed(cand.confirmations)


def unverifiable(
    report: Report,
    search: Search,
    cand: Candidate | None,
    policy: ConfirmationPolicy,
    limit: int,
) -> bool:
    """Nothing confirmed, and views could not be verified: too many of them, or the search
    is ending; or the search ended without reaching a single room (a base that does not
    drive). A robot that heard trouble and cannot verify it must tell someone."""
    if confirmed(cand, policy):
        return False
    if searched_nothing(search):
        return True
    if report.unverified == 0:
        return False
    return report.unverified >= limit or search.all_cleared or report.budget_exhausted


def searched_nothing(search: Search) -> bool:
    """Every room was skipped as unreachable and none was checked."""
    return search.all_cleared and not search.rooms_checked and bool(search.rooms_skipped)


class FindUnverified(RecordBehaviour):
    """Make the "could not verify" finding: the best unverified view, named by the room
    the sound most likely came from (the first inference's likeliest room)."""

    def __init__(self, name: str = "Could not verify it") -> None:
        super().__init__(name, reads=(TRIGGER, SEARCH), writes=(REPORT,), logs=True)

    def update(self) -> Status:
        report: Report = self.get(REPORT)
        trigger: Trigger | None = self.get_or(TRIGGER)
        search: Search = self.get(SEARCH)
        timeline: Timeline = self.get(TIMELINE)
        room = next(
            (
                str(max(e["rooms"], key=lambda r: float(e["rooms"][r])))
                for e in timeline.entries
                if e.get("kind") == "posterior" and e.get("rooms")
            ),
            search.target_room or "",
        )
        view = report.unverified_view
        room = room or (view.view_room if view is not None else None) or ""
        label = trigger.event.label if trigger is not None else "a sound"
        if view is not None:
            point: Point = view.view_point
        elif search.target is not None:
            point = search.target
        else:
            point = (0.0, 0.0)
        finding = CouldNotVerify(
            emergency_class=trigger.emergency_class if trigger is not None else None,
            view_room=room or "unknown",
            view_point=point,
            reasoning=f"heard {label} from the {room or 'home'}, "
            + (
                "could not reach any room to look"
                if searched_nothing(search)
                else "could not verify"
            ),
            why=(view.reasoning if view is not None else "")
            or (
                f"could not reach any room to look ({len(search.rooms_skipped)} unreachable)"
                if searched_nothing(search)
                else "the verifier did not answer"
            ),
            image_jpeg_b64=view.image_jpeg_b64 if view is not None else "",
        )
        self.set(REPORT, replace(report, finding=finding))
        self.log("could_not_verify", reasoning=finding.reasoning)
        return Status.SUCCESS


def positive(view: VerifyResult | None) -> bool:
    """Whether a verdict says emergency."""
    return view is not None and view.outcome == "emergency"


def agrees(view: VerifyResult | None, cand: Candidate | None, policy: ConfirmationPolicy) -> bool:
    """Whether a positive verdict confirms the candidate (the policy: same class)."""
    return (
        positive(view)
        and cand is not None
        and view is not None
        and policy.agrees(cand.emergency_class, view.emergency_class)
    )


def confirm_candidate(cand: Candidate | None, view: VerifyResult | None) -> Candidate:
    """One more agreeing view; the clearest one is kept for the alert."""
    assert cand is not None and view is not None
    clearer = view.confidence >= cand.view.confidence
    kept = (
        view.model_copy(update={"image_jpeg_b64": view.image_jpeg_b64 or cand.view.image_jpeg_b64})
        if clearer
        else cand.view
    )
    return Candidate(kept, cand.confirmations + 1, view.pose)


def _detection(view: VerifyResult) -> VerifyResult:
    """The view with the place the verifier flagged as its point and room (the alert's)."""
    if view.where is None:
        return view
    return view.model_copy(
        update={"view_point": view.where, "view_room": view.where_room or view.view_room}
    )


def _evidence(cand: Candidate, policy: ConfirmationPolicy) -> Evidence:
    if cand.evidence is not None:
        return cand.evidence
    first = cand.view  # restored after a restart: the test starts again from it
    return policy.start((first.pose.x, first.pose.y), first.view_point)


def start_candidate(view: VerifyResult, policy: ConfirmationPolicy) -> Candidate:
    """A first "yes" as a candidate; in ``sequential`` mode with the test's first evidence."""
    if not policy.sequential:
        return Candidate(view)
    kept = _detection(view)
    return Candidate(kept, evidence=policy.start((view.pose.x, view.pose.y), kept.view_point))


def look_evidence(
    cand: Candidate, view: VerifyResult | None, policy: ConfirmationPolicy
) -> Evidence:
    """The sequential test's evidence after this look: an agreeing "yes" (same class, same
    place), or anything else, which the test weighs as a "no" where it was in view."""
    ev = _evidence(cand, policy)
    if view is None:
        return ev
    yes = (
        positive(view)
        and policy.agrees(cand.emergency_class, view.emergency_class)
        and policy.same_place(ev.target, view.where)
    )
    return policy.update(ev, (view.pose.x, view.pose.y), view.pose.yaw, yes)


def rejected(view: VerifyResult | None, cand: Candidate | None, policy: ConfirmationPolicy) -> bool:
    """Whether the sequential test rejects the candidate after this look."""
    return cand is not None and policy.decide(look_evidence(cand, view, policy)) == REJECT


def weigh_look(
    cand: Candidate | None, view: VerifyResult | None, policy: ConfirmationPolicy
) -> Candidate | None:
    """The candidate after one more look (``sequential``); its clearest "yes" kept."""
    assert cand is not None
    ev = look_evidence(cand, view, policy)
    if view is not None and len(ev.yes_views) > len(_evidence(cand, policy).yes_views):
        better = replace(confirm_candidate(cand, _detection(view)), evidence=ev)
        return replace(better, view=better.view.model_copy(update={"view_point": ev.target}))
    return replace(cand, evidence=ev)


def facing_candidate(
    pose: Pose | None, cand: Candidate | None, policy: ConfirmationPolicy, turn_deg: float
) -> bool:
    """Whether the robot faces the candidate to within half a turn (or cannot tell)."""
    if pose is None or cand is None:
        return True
    target = _evidence(cand, policy).target
    off = wrap(policy.facing((pose.x, pose.y), target) - pose.yaw)
    return abs(off) <= math.radians(turn_deg) / 2 + 1e-6


# A drive stopped by the way itself (no plan, blocked, a bump): another standpoint may
# still be reached. Budget, outages and faults are not the standpoint's fault.
UNREACHED = frozenset({ErrorCode.PLAN_FAILED, ErrorCode.BLOCKED, ErrorCode.COLLISION})


class GoToNextView(SkillAction[NavigateGoal, NavigateResult]):
    """Drive to where the next look tells most about the candidate (``sequential``): the
    policy's fresh standpoint nearest in steps, on the backend's map.

    With ``instead``, this is the second choice after a drive that failed: it drives
    only when that one could not reach its standpoint (:data:`UNREACHED`), else it
    fails at once without sending a goal.
    """

    skill = NAVIGATE

    def __init__(
        self, policy: ConfirmationPolicy, name: str = "Go to the next view", instead: bool = False
    ) -> None:
        reads = (*POSE_KEYS, skill_code_key(NAVIGATE.name)) if instead else POSE_KEYS
        super().__init__(name, reads=reads, writes=(CANDIDATE,))
        self.policy = policy
        self.instead = instead
        self._skip = False
        self._context: TreeContext | None = None
        self._stand: tuple[float, float] | None = None

    def initialise(self) -> None:
        self._skip = self.instead and self.get_or(skill_code_key(NAVIGATE.name)) not in UNREACHED
        if not self._skip:
            super().initialise()

    def update(self) -> Status:
        if self._skip:
            self.feedback_message = "the first drive failed for a reason another spot won't fix"
            return Status.FAILURE
        return super().update()

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self._context = kwargs["context"]

    def goal(self) -> NavigateGoal:
        cand: Candidate | None = self.get_or(CANDIDATE)
        assert cand is not None, "Go to the next view needs a candidate"
        pose: Pose = self.pose_now() or cand.last_pose or cand.view.pose
        here = (pose.x, pose.y)
        floor = self._context.floor() if self._context is not None else None
        if floor is None:
            return NavigateGoal(target=here, max_steps=1)  # no map: look from here
        info, grid = floor
        ev = _evidence(cand, self.policy)
        stand = self.policy.next_view(
            ev, (pose.x, pose.y, pose.yaw), grid, info.robot_radius, info.forward_m, info.turn_deg
        )
        if stand is None:
            # Nowhere fresh to look from: this is the candidate's last look.
            last = replace(ev, looks=max(ev.looks, self.policy.max_looks - 1))
            self.set(CANDIDATE, replace(cand, evidence=last))
            stand = here
        self._stand = stand if stand != here else None
        return NavigateGoal(target=stand, max_steps=200, tolerance=self.policy.stand_tolerance_m)

    def on_failure(self, result: SkillResult[NavigateResult]) -> Status:
        # Not reached: the next choice (the tree tries once more) avoids that standpoint.
        cand: Candidate | None = self.get_or(CANDIDATE)
        if cand is not None and self._stand is not None and result.code in UNREACHED:
            ev = _evidence(cand, self.policy)
            blocked = replace(ev, blocked=(*ev.blocked, self._stand))
            self.set(CANDIDATE, replace(cand, evidence=blocked))
        return super().on_failure(result)


class FaceCandidate(SkillAction[ScanGoal, ScanResult]):
    """Turn on the spot to face the candidate, the shorter way round."""

    skill = SCAN

    def __init__(self, policy: ConfirmationPolicy, name: str = "Face it") -> None:
        super().__init__(name, reads=(CANDIDATE, *POSE_KEYS))
        self.policy = policy

    def goal(self) -> ScanGoal:
        cand: Candidate | None = self.get_or(CANDIDATE)
        pose = self.pose_now()
        assert cand is not None and pose is not None, "Face it needs a candidate and a pose"
        target = _evidence(cand, self.policy).target
        off = wrap(self.policy.facing((pose.x, pose.y), target) - pose.yaw)
        # Whole turns of the policy's size (the scan skill rounds a part up to a turn).
        step = self.policy.turn_deg or 15.0
        turns = max(1, round(abs(math.degrees(off)) / step))
        return ScanGoal(degrees=turns * step, direction="left" if off > 0 else "right")


class Weigh(RecordBehaviour):
    """A change to the candidate made from the latest verdict: ``fn(candidate, view)``.

    ``note``: an optional timeline entry made from the candidate before the change.
    """

    def __init__(
        self,
        name: str,
        fn: Callable[[Candidate | None, VerifyResult | None], Candidate | None],
        note: Callable[[Candidate | None], dict[str, Any] | None] | None = None,
    ) -> None:
        super().__init__(name, reads=(VIEW,), writes=(CANDIDATE,), logs=note is not None)
        self.fn = fn
        self.note = note

    def update(self) -> Status:
        cand: Candidate | None = self.get_or(CANDIDATE)
        if self.note is not None:
            entry = self.note(cand)
            if entry is not None:
                self.log(**entry)
        self.set(CANDIDATE, self.fn(cand, self.get_or(VIEW)))
        return Status.SUCCESS


class RaiseAlert(SkillAction[AlertGoal, AlertResult]):
    skill = ALERT

    def __init__(self, name: str = "RaiseAlert", unverified: bool = False) -> None:
        super().__init__(name, reads=(CANDIDATE, SEARCH, TRIGGER))
        self.unverified = unverified

    def goal(self) -> AlertGoal:
        cand: Candidate | None = self.get_or(CANDIDATE)
        report: Report = self.get(REPORT)
        found = report.finding if self.unverified else (cand.view if cand else None)
        assert found is not None, f"{self.name}: nothing to alert about"
        search: Search = self.get(SEARCH)
        trigger: Trigger | None = self.get_or(TRIGGER)
        emergency_class = found.emergency_class or (trigger.emergency_class if trigger else None)
        assert emergency_class is not None, f"{self.name}: an alert needs an emergency class"
        return AlertGoal(
            emergency_class=emergency_class,
            room=found.view_room or search.target_room or "unknown",
            position=found.view_point,
            confidence=found.confidence,
            reasoning=found.reasoning,
            image_jpeg_b64=found.image_jpeg_b64,
            trigger_label=trigger.event.label if trigger else "",
            kind="could_not_verify" if self.unverified else "emergency",
        )

    def on_success(self, data: AlertResult) -> Status:
        report: Report = self.get(REPORT)
        self.set(REPORT, replace(report, alert_id=data.alert_id))
        return Status.SUCCESS


class WorldQuery(RecordBehaviour):
    """A non-blocking query of the world model; subclasses build the request and use the reply.

    The world model's liveliness token is watched: a query to a world model that
    is gone fails at once with ``SERVER_DIED`` instead of waiting out its timeout.
    """

    def __init__(
        self, name: str, reads: tuple[str, ...] = (), writes: tuple[str, ...] = ()
    ) -> None:
        super().__init__(name, reads=(*POSE_KEYS, *reads), writes=(REPORT, *writes), logs=True)
        self.session: zenoh.Session | None = None
        self.keys: Keys | None = None
        self.timeout_s = 5.0
        self._lock = threading.Lock()
        self._reply: Posterior | str | None = None
        self._sent = 0.0
        self._wake: threading.Event | None = None
        self._alive: Liveliness | None = None
        self._generation = 0

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self.session = context.session
        self.keys = context.keys
        self._wake = context.wake
        self.timeout_s = context.settings.setup_timeout_s
        self._alive = context.watch("world_model")
        if not self._alive.wait(context.settings.setup_timeout_s):
            raise RuntimeError(
                f"{self.name}: the world model is not running "
                f"(no liveliness token within {context.settings.setup_timeout_s} s)"
            )

    def robot(self) -> tuple[float, float] | None:
        pose = self.pose_now()
        return (pose.x, pose.y) if pose is not None else None

    def request(self) -> WorldRequest:
        raise NotImplementedError

    def use(self, posterior: Posterior) -> Status:
        return Status.SUCCESS

    def initialise(self) -> None:
        assert self.session is not None and self.keys is not None, (
            f"{self.name}: setup() was not called"
        )
        with self._lock:
            self._reply = None
        self._sent = time.monotonic()
        if self._alive is not None:
            self._generation = self._alive.generation
            if not self._alive.alive:
                return  # update() reports it

        def on_reply(reply: zenoh.Reply) -> None:
            try:
                if reply.ok is None:
                    value: Posterior | str = reply.err.payload.to_string() if reply.err else "error"
                else:
                    value = decode(Posterior, payload_bytes(reply.ok))
            except SchemaError as exc:
                value = str(exc)
            with self._lock:
                self._reply = value
            if self._wake is not None:
                self._wake.set()

        self.session.get(
            self.keys.world_query,
            on_zenoh_thread(on_reply),
            payload=self.request().encode(),
            encoding=JSON,
            timeout=self.timeout_s,
        )

    def _fail(self, code: str, message: str) -> Status:
        report: Report = self.get(REPORT)
        if report.fault is None:
            self.set(REPORT, replace(report, fault=Fault("world_model", code, message)))
        self.feedback_message = f"{code}: {message}"
        return Status.FAILURE

    def _wait(self, code: str, message: str) -> Status:
        """The world model went away: an outage the response waits out."""
        report: Report = self.get(REPORT)
        if report.down is None and report.fault is None:
            outage = Outage("world_model", code, message, time.time(), self._generation)
            self.set(REPORT, replace(report, down=outage))
        self.log("world_error", message=f"{code}: {message}")
        self.feedback_message = f"{code}: {message}"
        return Status.FAILURE

    def update(self) -> Status:
        with self._lock:
            reply = self._reply
        if reply is None:
            if self._alive is not None and not self._alive.alive:
                return self._wait(ErrorCode.SERVER_DIED, "the world model went away")
            if time.monotonic() - self._sent > self.timeout_s:
                return self._fail(ErrorCode.TIMEOUT, "the world model did not answer")
            return Status.RUNNING
        if isinstance(reply, str):
            self.feedback_message = reply
            self.log("world_error", message=reply)
            return Status.FAILURE
        return self.use(reply)


class InferRoom(WorldQuery):
    """Ask the world model which room to search, from here, given every sound heard.

    The world model takes audio events straight from perception; the request
    only names the newest one the answer must include. ``retarget_only``
    (re-inference while driving): a choice that cannot be driven to leaves the
    search as it is.
    """

    def __init__(self, name: str = "Infer room", retarget_only: bool = False) -> None:
        super().__init__(name, reads=(HEARD,), writes=(SEARCH,))
        self.retarget_only = retarget_only

    def request(self) -> WorldRequest:
        return WorldRequest(op="posterior", robot=self.robot())

    def use(self, posterior: Posterior) -> Status:
        search: Search = self.get(SEARCH)
        if search.tracks_views != posterior.tracks_views:
            search = replace(search, tracks_views=posterior.tracks_views)
        heard: tuple[str, int] | None = self.get_or(HEARD)
        if heard is not None and heard != search.inferred:
            search = replace(search, inferred=heard)
            self.log(
                "posterior",
                rooms=posterior.rooms,
                best=posterior.best,
                grounding=posterior.grounding,
            )
        if posterior.best is None:
            if not self.retarget_only:
                search = replace(search, all_cleared=True)
        elif posterior.target is None:
            self.feedback_message = f"no way into {posterior.best} from here"
            self.log("world_error", message=self.feedback_message)
            if not self.retarget_only:
                search = replace(search.next_room(posterior.best, None), no_way_in=True)
        elif posterior.best != search.target_room:
            search = search.next_room(posterior.best, posterior.target)
            self.log("target", room=posterior.best, p=posterior.rooms.get(posterior.best, 0.0))
        elif not search.arrived:
            search = replace(search, target=posterior.target)
        self.set(SEARCH, search)
        return Status.SUCCESS


class ReportRoom(WorldQuery):
    """Tell the world model what became of the target room (checked, or unreachable)."""

    def __init__(self, name: str, kind: str) -> None:
        super().__init__(name, writes=(SEARCH,))
        self.kind = kind

    def request(self) -> WorldRequest:
        search: Search = self.get(SEARCH)
        assert search.target_room is not None
        coverage = min(1.0, search.scan_done_deg / 360.0) if self.kind == "room_checked" else 0.0
        obs = Observation(
            kind=self.kind,  # type: ignore[arg-type]
            room=search.target_room,
            t=time.time(),
            coverage=coverage,
        )
        return WorldRequest(op="observe", observation=obs, robot=self.robot())

    def use(self, posterior: Posterior) -> Status:
        search: Search = self.get(SEARCH)
        room = search.target_room
        assert room is not None
        if self.kind == "room_checked":
            search = replace(search, rooms_checked=(*search.rooms_checked, room))
            self.log("room_checked", room=room)
        else:
            search = replace(search, rooms_skipped=(*search.rooms_skipped, room))
            self.log("room_skipped", room=room)
        self.set(SEARCH, search.next_room(None, None))
        return Status.SUCCESS


def saw_nothing(view: VerifyResult | None) -> bool:
    """Whether a verdict is a clear "nothing here" (not an emergency, not unverified)."""
    return view is not None and view.outcome not in ("emergency", "unverified")


class ReportView(WorldQuery):
    """Tell the world model what a look that found nothing had in view (where the robot
    stood, which way it faced): a glimpse through a door counts as coverage of that room."""

    def __init__(self, name: str = "Note what it saw") -> None:
        super().__init__(name, reads=(SEARCH,))

    def request(self) -> WorldRequest:
        search: Search = self.get(SEARCH)
        pose = self.pose_now()
        assert search.target_room is not None and pose is not None
        obs = Observation(
            kind="viewed",
            room=search.target_room,
            t=time.time(),
            position=(pose.x, pose.y),
            yaw=pose.yaw,
        )
        return WorldRequest(op="observe", observation=obs, robot=self.robot())


class PlanScan(WorldQuery):
    """Ask the world model how far to turn in the room just reached: only the headings
    that show floor of it not yet seen (the ``partial_scan`` inference option), else 360°."""

    def __init__(self, name: str = "Plan the scan") -> None:
        super().__init__(name, writes=(SEARCH,))

    def request(self) -> WorldRequest:
        pose = self.pose_now()
        return WorldRequest(
            op="scan", robot=self.robot(), yaw=pose.yaw if pose is not None else None
        )

    def use(self, posterior: Posterior) -> Status:
        search: Search = self.get(SEARCH)
        goal = 360.0 if posterior.scan_deg is None else posterior.scan_deg
        if posterior.best != search.target_room:
            goal = 360.0  # planned for another room (new audio moved the target): look fully
        self.set(SEARCH, replace(search, scan_goal_deg=goal, scan_planned=True))
        if goal < 360.0:
            self.log("scan_planned", room=search.target_room, degrees=goal)
        return Status.SUCCESS


def heard_entry(event: AudioEvent) -> dict[str, Any]:
    """A sound in the timeline: what, how sure, which way, and from where it was heard."""
    pose = event.robot_pose
    return {
        "label": event.label,
        "score": event.score,
        "emergency_class": event.emergency_class,
        "direction": event.direction,
        "direction_sigma": event.direction_sigma,
        "at": None if pose is None else (pose.x, pose.y),
    }


class HearSound(RecordBehaviour):
    """A new sound was heard: remember which (it is handled once) and log it."""

    def __init__(self, name: str = "Note the sound") -> None:
        super().__init__(name, reads=(SENSORS_AUDIO_EVENT,), writes=(HEARD,), logs=True)

    def update(self) -> Status:
        event: AudioEvent = self.get(SENSORS_AUDIO_EVENT)
        self.set(HEARD, event_id(event))
        self.log("heard", **heard_entry(event))
        return Status.SUCCESS


def new_sound(event: AudioEvent | None, heard: tuple[str, int] | None) -> bool:
    """Whether ``event`` is not the last sound the tree acted on (by identity)."""
    return event is not None and event_id(event) != heard


class StartIncident(WorldQuery):
    """A triggering sound was heard while idle: open an incident, reset the world model.

    The world model already has the sound (from perception); the reset keeps it
    and every later one, and forgets what came before.
    """

    def __init__(self, name: str = "Open incident") -> None:
        super().__init__(
            name,
            reads=(SENSORS_AUDIO_EVENT,),
            writes=(TRIGGER, SEARCH, CANDIDATE, OUTCOME, TIMELINE, HEARD, VIEW),
        )

    def initialise(self) -> None:
        event: AudioEvent = self.get(SENSORS_AUDIO_EVENT)
        self.set(TRIGGER, Trigger(event, event.emergency_class))
        self.set(SEARCH, Search())
        self.set(CANDIDATE, None)
        self.set(VIEW, None)
        self.set(REPORT, Report())
        self.set(OUTCOME, None)
        self.set(TIMELINE, Timeline())
        self.set(HEARD, event_id(event))
        self.log("heard", **heard_entry(event))
        super().initialise()
        # The world model this reset goes to knows the incident from its start.
        self.set(SEARCH, Search(world_generation=self._generation))

    def request(self) -> WorldRequest:
        epoch, seq = self.get(HEARD)
        return WorldRequest(op="reset", robot=self.robot(), audio_seq=seq, audio_epoch=epoch)


class RetellWorld(WorldQuery):
    """The world model is new to the open incident (it restarted, or the tree did):
    reset it with the incident's sounds and what the search found out, so it does
    not send the robot back to rooms already checked, or forget what was heard."""

    def __init__(self, name: str = "Tell the world model the incident") -> None:
        super().__init__(name, reads=(TRIGGER, SENSORS_AUDIO_EVENT, HEARD), writes=(SEARCH,))

    def request(self) -> WorldRequest:
        trigger: Trigger = self.get(TRIGGER)
        search: Search = self.get(SEARCH)
        sounds = [trigger.event]
        latest: AudioEvent | None = self.get_or(SENSORS_AUDIO_EVENT)
        heard = self.get_or(HEARD)
        if latest is not None and event_id(latest) == heard and heard != event_id(trigger.event):
            sounds.append(latest)
        now = time.time()
        observations = [
            Observation(kind="room_checked", room=r, t=now) for r in search.rooms_checked
        ]
        observations += [
            Observation(kind="room_unreachable", room=r, t=now) for r in search.rooms_skipped
        ]
        return WorldRequest(
            op="reset",
            robot=self.robot(),
            audio_seq=trigger.event.seq,
            audio_epoch=trigger.event.epoch,
            sounds=sounds,
            observations=observations,
        )

    def use(self, posterior: Posterior) -> Status:
        search: Search = self.get(SEARCH)
        self.set(SEARCH, replace(search, world_generation=self._generation))
        self.log("world_retold", rooms_checked=list(search.rooms_checked))
        log.info(
            "told the world model the open incident (%d rooms done)",
            len(search.rooms_checked) + len(search.rooms_skipped),
        )
        return Status.SUCCESS


class ReportOutcome(RecordBehaviour):
    """Close the incident and publish its outcome (alert, all clear, budget, failure)."""

    def __init__(self, name: str, outcome: str, unverified: bool = False) -> None:
        super().__init__(
            name,
            reads=(SEARCH, CANDIDATE, SENSORS_POSE),
            writes=(TRIGGER, REPORT, OUTCOME),
            logs=True,
        )
        self.outcome = outcome
        self.unverified = unverified
        self.session: zenoh.Session | None = None
        self.keys: Keys | None = None

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self.session = context.session
        self.keys = context.keys

    def update(self) -> Status:
        search: Search = self.get(SEARCH)
        report: Report = self.get(REPORT)
        cand: Candidate | None = self.get_or(CANDIDATE)
        pose: Pose | None = self.get_or(SENSORS_POSE)
        message = ""
        found = report.finding if self.unverified else (cand.view if cand else None)
        if self.outcome == "failed" and report.fault:
            f = report.fault
            message = f"{f.skill}: {f.code}: {f.message}"
        elif self.unverified and report.finding is not None:
            message = (
                f"{report.finding.reasoning}: {report.unverified} view(s) unverified "
                f"({report.finding.why})"
            )
        elif report.unverified:
            message = f"{report.unverified} view(s) could not be verified"
        alert = self.outcome == "alert"
        msg = Outcome(
            outcome=self.outcome,  # type: ignore[arg-type]
            rooms_checked=list(search.rooms_checked),
            steps=pose.step if pose is not None else 0,
            t=time.time(),
            alert_room=(
                ((found.view_room if found else None) or search.target_room) if alert else None
            ),
            emergency_class=(found.emergency_class if found else None) if alert else None,
            message=clip(message),
        )
        self.log("outcome", outcome=self.outcome, room=msg.alert_room, message=message)
        self.set(TRIGGER, None)
        self.set(REPORT, replace(report, reported=True))
        self.set(OUTCOME, msg)
        if self.session is not None and self.keys is not None:
            self.session.put(self.keys.outcome, msg.encode(), encoding=JSON)
        return Status.SUCCESS


def cannot_hear(health: dict[str, Health] | None, alive: dict[str, bool] | None) -> list[str]:
    """Why the robot cannot hear: deaf or dead microphones, a perception that is gone,
    or (in the simulator, where the sound comes from it) a backend that is gone."""
    why = [
        f"{c} {h.state} ({h.message})"
        for c, h in sorted((health or {}).items())
        # Only hearing counts: a dead camera or base is reported, but the robot still listens.
        if c != "tree" and (h.state == "deaf" or (h.state == "dead" and c.startswith("microphone")))
    ]
    if alive is not None and alive.get("listen") is False:
        why.append("perception not running (no liveliness token)")
    if alive is not None and alive.get("backend") is False:
        why.append("backend not running (no liveliness token)")
    return why


def not_running(alive: dict[str, bool] | None) -> list[str]:
    """Components seen once whose token is gone now, other than those that stop the hearing."""
    return sorted(c for c, up in (alive or {}).items() if not up and c not in HEARING)


HEARING = ("listen", "backend")  # their loss is "cannot hear"


class HoldDeaf(RecordBehaviour):
    """The robot cannot hear: hold, RUNNING, so no listen is retried at the tick rate.

    "Report health" says why on ``health/tree``, so an operator sees why the robot is idle.
    """

    def __init__(self, name: str = "Hold while deaf") -> None:
        super().__init__(name, reads=(SENSORS_HEALTH, SENSORS_ALIVE))

    def update(self) -> Status:
        why = cannot_hear(self.get_or(SENSORS_HEALTH), self.get_or(SENSORS_ALIVE))
        self.feedback_message = "cannot hear: " + ", ".join(why)
        return Status.RUNNING


class WaitForComponent(RecordBehaviour):
    """A component the response needs went away (``/incident/report`` names it): hold
    until its token is back, then let the response go on where it was.

    Back means a later generation of its token: a hung component whose token had
    not yet expired when its goal failed is not taken for back. Not back within
    ``tree.component_wait_s``, it becomes the incident's fault: ``failed``.
    """

    def __init__(self, name: str = "Wait for it to come back") -> None:
        super().__init__(name, writes=(REPORT,), logs=True)
        self.context: TreeContext | None = None
        self.wait_s = 60.0

    def setup(self, **kwargs: Any) -> None:
        self.context = kwargs["context"]
        self.wait_s = self.context.settings.component_wait_s

    def initialise(self) -> None:
        down: Outage | None = self.get(REPORT).down
        if down is not None:
            self.log("waiting", component=down.component, code=down.code, message=down.message)
            log.warning(
                "waiting for %s to come back (%s: %s)",
                down.component,
                down.code,
                clip(down.message),
            )

    def update(self) -> Status:
        assert self.context is not None, f"{self.name}: setup() was not called"
        report: Report = self.get(REPORT)
        down = report.down
        if down is None:
            return Status.SUCCESS
        watch = self.context.watch(down.component)
        waited = time.time() - down.since
        if watch.alive and watch.generation > down.generation:
            self.set(REPORT, replace(report, down=None))
            self.log("resumed", component=down.component, after_s=round(waited, 2))
            log.info("%s is back after %.1f s: the response goes on", down.component, waited)
            return Status.SUCCESS
        if waited > self.wait_s:
            fault = Fault(
                down.component, down.code, f"{down.message}; not back within {self.wait_s:g} s"
            )
            self.set(REPORT, replace(report, down=None, fault=fault))
            return Status.FAILURE
        self.feedback_message = f"waiting for {down.component} ({down.code})"
        return Status.RUNNING


class ReportHealth(RecordBehaviour):
    """The tree's own health on ``health/tree``: ``degraded`` while it cannot hear, a
    component it uses is gone, or the response waits for one; ``ok`` once it is over.

    Said on every change and repeated every ``repeat_s`` while degraded, so a monitor
    that joins late (or a network that was down) hears it too. Never fails: it only
    reports; the decisions are the branches' (``Cannot hear``, ``Component down``).
    """

    def __init__(self, name: str = "Report health", repeat_s: float = 2.0) -> None:
        super().__init__(name, reads=(SENSORS_HEALTH, SENSORS_ALIVE, REPORT, TRIGGER))
        self.repeat_s = repeat_s
        self.session: zenoh.Session | None = None
        self.keys: Keys | None = None
        self._reported: list[str] = []
        self._said_at = 0.0

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self.session = context.session
        self.keys = context.keys

    def problems(self) -> list[str]:
        alive: dict[str, bool] | None = self.get_or(SENSORS_ALIVE)
        found = []
        deaf = cannot_hear(self.get_or(SENSORS_HEALTH), alive)
        if deaf:
            found.append("cannot hear: " + ", ".join(deaf))
        gone = not_running(alive)
        if gone:
            found.append("not running: " + ", ".join(gone))
        report: Report | None = self.get_or(REPORT)
        if self.get_or(TRIGGER) is not None and report is not None and report.down is not None:
            d = report.down
            found.append(f"waiting for {d.component} ({d.code}: {d.message})")
        return found

    def update(self) -> Status:
        found = self.problems()
        now = time.monotonic()
        if found:
            if found != self._reported or now - self._said_at > self.repeat_s:
                self._put("degraded", "; ".join(found))
                self._reported, self._said_at = found, now
        elif self._reported:
            deaf_only = len(self._reported) == 1 and self._reported[0].startswith("cannot hear")
            self._put("ok", "hearing again" if deaf_only else "every component running")
            self._reported = []
        self.feedback_message = "; ".join(self._reported) or "ok"
        return Status.SUCCESS

    def _put(self, state: str, message: str) -> None:
        if self.session is None or self.keys is None:
            return
        health = Health(
            component="tree",
            state=state,  # type: ignore[arg-type]
            t=time.time(),
            message=clip(message),
        )
        try:
            self.session.put(self.keys.health("tree"), health.encode(), encoding=JSON)
        except zenoh.ZError:
            log.debug("health/tree not published: session closing")


__all__ = [
    "FaceCandidate",
    "FindUnverified",
    "GoToNextView",
    "NoteUnverified",
    "searched_nothing",
    "unverifiable",
    "Weigh",
    "agrees",
    "confirm_candidate",
    "facing_candidate",
    "look_evidence",
    "rejected",
    "start_candidate",
    "weigh_look",
    "confirmed",
    "positive",
    "ApproachCandidate",
    "HearSound",
    "InferRoom",
    "Listen",
    "NavigateLeg",
    "RaiseAlert",
    "HoldDeaf",
    "ReportHealth",
    "WaitForComponent",
    "ReportOutcome",
    "RetellWorld",
    "ReportRoom",
    "ReportView",
    "PlanScan",
    "saw_nothing",
    "StartIncident",
    "Turn",
    "VerifyView",
    "WorldQuery",
    "cannot_hear",
    "far_from_candidate",
    "new_sound",
]

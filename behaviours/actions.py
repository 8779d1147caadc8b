"""Leaves of the response: skill clients and world-model queries."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import py_trees
import zenoh
from py_trees.common import Access, Status

from behaviours.base import IncidentBehaviour, SkillAction
from behaviours.context import TreeContext
from behaviours.state import (
    INCIDENT,
    OUTCOME,
    SENSORS_AUDIO_EVENT,
    SENSORS_HEALTH,
    SENSORS_POSE,
    WORLD_POSTERIOR,
    CouldNotVerify,
    Incident,
    is_new_event,
    take_event,
)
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
    EmergencyClass,
    ErrorCode,
    Health,
    ListenGoal,
    ListenResult,
    NavigateGoal,
    NavigateResult,
    Observation,
    Outcome,
    Pose,
    Posterior,
    ScanGoal,
    ScanResult,
    SchemaError,
    SkillResult,
    VerifyGoal,
    VerifyOutcome,
    VerifyResult,
    WorldRequest,
    decode,
)
from interfaces.session import JSON, on_zenoh_thread, payload_bytes


class Listen(SkillAction[ListenGoal, ListenResult]):
    """Collect audio; a triggering event goes to ``/sensors/audio_event``."""

    skill = LISTEN

    def __init__(self, name: str = "Listen") -> None:
        super().__init__(name, keys={SENSORS_AUDIO_EVENT: Access.WRITE})

    def goal(self) -> ListenGoal:
        return ListenGoal()

    def on_success(self, data: ListenResult) -> Status:
        if data.event is not None:
            self.bb.set(SENSORS_AUDIO_EVENT, data.event)
        return Status.SUCCESS


class NavigateLeg(SkillAction[NavigateGoal, NavigateResult]):
    """Drive towards the incident's target for at most one leg of steps."""

    skill = NAVIGATE

    def __init__(self, name: str = "NavigateLeg") -> None:
        super().__init__(name)
        self.leg_steps = 12

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self.leg_steps = kwargs["context"].settings.leg_steps

    def goal(self) -> NavigateGoal:
        inc = self.incident
        assert inc.target is not None, "NavigateLeg needs a target (InferRoom runs first)"
        return NavigateGoal(target=inc.target, room=inc.target_room, max_steps=self.leg_steps)

    def on_success(self, data: NavigateResult) -> Status:
        inc = self.incident
        inc.legs += 1
        inc.nav_failures = 0
        if data.arrived:
            inc.arrived = True
            inc.log("arrived", room=inc.target_room, pose=data.pose.to_dict())
        return Status.SUCCESS


class ApproachCandidate(NavigateLeg):
    """Drive a few steps towards what looked like an emergency: the next look is from a
    genuinely different viewpoint (and closer, so a real emergency is clearer)."""

    def __init__(self, name: str = "Approach", steps: int = 4) -> None:
        super().__init__(name)
        self.steps = steps

    def goal(self) -> NavigateGoal:
        # Straight ahead, where the camera was looking, stopping a metre short of
        # what it looked at (a person on the floor is not an obstacle on the map).
        inc = self.incident
        assert inc.candidate is not None, "Approach needs a candidate (VerifyView runs first)"
        pose = inc.candidate_pose or inc.candidate.pose
        point = inc.candidate.view_point
        x, y, yaw = pose.x, pose.y, pose.yaw
        ahead = max(0.0, min(0.6, math.dist((x, y), (point[0], point[1])) - 1.0))
        target = (x + ahead * math.cos(yaw), y + ahead * math.sin(yaw))
        return NavigateGoal(target=target, max_steps=self.steps)

    def on_success(self, data: NavigateResult) -> Status:
        return Status.SUCCESS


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
            self._deg = settings.scan_leg_deg if self.counts_for_scan else settings.confirm_turn_deg

    def goal(self) -> ScanGoal:
        return ScanGoal(degrees=self._deg, direction=self.direction)  # type: ignore[arg-type]

    @property
    def turn_deg(self) -> float:
        return self._deg


class VerifyView(SkillAction[VerifyGoal, VerifyResult]):
    """Ask the verifier about the current view; positives become a candidate, then a finding.

    A first positive view is only a *candidate*; ``confirm_views`` positives
    (the others from different viewpoints) make it a confirmed emergency, so
    one mistaken look at a decoy does not call emergency services.
    """

    skill = VERIFY

    def __init__(self, name: str, context_label: str) -> None:
        super().__init__(name, keys={SENSORS_POSE: Access.READ})
        self.context_label = context_label
        self.confirm_views = 2

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self.confirm_views = kwargs["context"].settings.confirm_views

    def goal(self) -> VerifyGoal:
        return VerifyGoal(context=self.context_label)

    def on_success(self, data: VerifyResult) -> Status:
        inc = self.incident
        inc.verify_calls += 1
        positive = data.outcome == VerifyOutcome.EMERGENCY
        inc.log(
            "verify",
            context=self.context_label,
            outcome=data.outcome,
            reasoning=data.reasoning,
            pose=data.pose.to_dict(),
        )
        if positive:
            cand = inc.candidate
            if cand is None or data.emergency_class != cand.emergency_class:
                # A first sighting, or one that disagrees with the candidate (flames where
                # a fallen person was seen): only agreeing views confirm each other.
                if cand is not None:
                    inc.log("candidate_replaced", reasoning=cand.reasoning)
                inc.candidate = data
                inc.candidate_pose = None
                inc.confirmations = 1
            else:
                inc.confirmations += 1
                inc.candidate_pose = data.pose
                # Keep the clearest view for the alert.
                if data.confidence >= cand.confidence:
                    image = data.image_jpeg_b64 or cand.image_jpeg_b64
                    inc.candidate = data.model_copy(update={"image_jpeg_b64": image})
                    # The newest view is the candidate now: where it was seen from is its pose.
                    inc.candidate_pose = None
            if inc.confirmations >= self.confirm_views:
                inc.found = inc.candidate
        elif self.context_label == "confirm" and inc.candidate is not None:
            inc.log("candidate_rejected", reasoning=inc.candidate.reasoning)
            inc.candidate = None
            inc.candidate_pose = None
            inc.confirmations = 0
        return Status.SUCCESS

    def on_failure(self, result: SkillResult[VerifyResult]) -> Status:
        if result.code == ErrorCode.VERIFY_UNAVAILABLE:
            # Could not verify is not "no": count it and report it in the outcome.
            inc = self.incident
            inc.unverified += 1
            inc.log("unverified", context=self.context_label, message=result.message)
            best = inc.unverified_view
            if result.data is not None:
                view = result.data.model_copy(update={"reasoning": result.message})
                # The best view to show a person: one looking into the room being searched,
                # with an image; the latest such one.
                if (
                    view.image_jpeg_b64
                    and (
                        best is None
                        or not best.image_jpeg_b64
                        or view.view_room == inc.target_room
                        or best.view_room != inc.target_room
                    )
                    or best is None
                ):
                    inc.unverified_view = view
            if self.context_label == "confirm":
                # A candidate that cannot be confirmed is dropped, never raised.
                self.incident.candidate = None
                self.incident.candidate_pose = None
                self.incident.confirmations = 0
            return Status.SUCCESS
        return super().on_failure(result)


class RaiseAlert(SkillAction[AlertGoal, AlertResult]):
    skill = ALERT

    def __init__(self, name: str = "RaiseAlert") -> None:
        super().__init__(name)

    def goal(self) -> AlertGoal:
        inc = self.incident
        found = inc.found
        assert found is not None, "RaiseAlert needs a confirmed emergency"
        return AlertGoal(
            emergency_class=found.emergency_class or inc.emergency_class or EmergencyClass.OTHER,
            room=found.view_room or inc.target_room or "unknown",
            position=found.view_point,
            confidence=found.confidence,
            reasoning=found.reasoning,
            image_jpeg_b64=found.image_jpeg_b64,
            trigger_label=inc.trigger.label if inc.trigger is not None else "",
            kind=found.kind if isinstance(found, CouldNotVerify) else "emergency",
        )

    def on_success(self, data: AlertResult) -> Status:
        self.incident.alert_id = data.alert_id
        return Status.SUCCESS


class WorldQuery(IncidentBehaviour):
    """A non-blocking query of the world model; subclasses build the request and use the reply."""

    def __init__(self, name: str) -> None:
        super().__init__(
            name, write=True, keys={SENSORS_POSE: Access.READ, WORLD_POSTERIOR: Access.WRITE}
        )
        self.session: zenoh.Session | None = None
        self.keys: Keys | None = None
        self.timeout_s = 5.0
        self._lock = threading.Lock()
        self._reply: Posterior | str | None = None
        self._sent = 0.0
        self._wake: threading.Event | None = None

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self.session = context.session
        self.keys = context.keys
        self._wake = context.wake
        self.timeout_s = context.settings.setup_timeout_s
        if not context.wait_alive("world_model", context.settings.setup_timeout_s):
            raise RuntimeError(
                f"{self.name}: the world model is not running "
                f"(no liveliness token within {context.settings.setup_timeout_s} s)"
            )

    def pose(self) -> Pose | None:
        try:
            value: Pose = self.bb.get(SENSORS_POSE)
            return value
        except KeyError:
            return None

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

    def update(self) -> Status:
        with self._lock:
            reply = self._reply
        if reply is None:
            if time.monotonic() - self._sent > self.timeout_s:
                self.incident.fatal = {
                    "skill": "world_model",
                    "code": ErrorCode.TIMEOUT,
                    "message": "the world model did not answer",
                }
                return Status.FAILURE
            return Status.RUNNING
        if isinstance(reply, str):
            self.feedback_message = reply
            self.incident.log("world_error", message=reply)
            return Status.FAILURE
        self.bb.set(WORLD_POSTERIOR, reply)
        return self.use(reply)


class InferRoom(WorldQuery):
    """Give new sounds to the world model and pick the room to search."""

    def __init__(self, name: str = "InferRoom") -> None:
        super().__init__(name)
        self._sent_event: AudioEvent | None = None

    def request(self) -> WorldRequest:
        inc = self.incident
        pose = self.pose()
        robot = (pose.x, pose.y) if pose is not None else None
        self._sent_event = inc.pending_audio[0] if inc.pending_audio else None
        if self._sent_event is not None:
            return WorldRequest(op="observe_audio", event=self._sent_event, robot=robot)
        return WorldRequest(op="posterior", robot=robot)

    def use(self, posterior: Posterior) -> Status:
        inc = self.incident
        if self._sent_event is not None:
            inc.pending_audio.pop(0)
            inc.log(
                "posterior",
                rooms=posterior.rooms,
                best=posterior.best,
                grounding=posterior.grounding,
            )
            if inc.pending_audio:
                # More sounds queued: take them one by one before deciding.
                return Status.RUNNING if self._resend() else Status.FAILURE
        if posterior.best is None:
            # Only the world model's own account says the house is cleared.
            done = set(posterior.checked) | set(posterior.unreachable)
            inc.all_cleared = len(done) >= len(posterior.rooms)
            return Status.FAILURE
        if posterior.target is None:
            self.feedback_message = f"no way into {posterior.best} from here"
            inc.log("world_error", message=self.feedback_message)
            return Status.FAILURE
        if posterior.best != inc.target_room:
            inc.new_room(posterior.best, posterior.target)
            inc.log("target", room=posterior.best, p=posterior.rooms.get(posterior.best, 0.0))
        elif posterior.target is not None and not inc.arrived:
            inc.target = posterior.target
        return Status.SUCCESS

    def _resend(self) -> bool:
        self.initialise()
        return True


class ReportRoom(WorldQuery):
    """Tell the world model what became of the target room (checked, or unreachable)."""

    def __init__(self, name: str, kind: str) -> None:
        super().__init__(name)
        self.kind = kind

    def request(self) -> WorldRequest:
        inc = self.incident
        assert inc.target_room is not None
        coverage = min(1.0, inc.scan_done_deg / 360.0) if self.kind == "room_checked" else 0.0
        obs = Observation(
            kind=self.kind,  # type: ignore[arg-type]
            room=inc.target_room,
            t=time.time(),
            coverage=coverage,
        )
        pose = self.pose()
        return WorldRequest(op="observe", observation=obs, robot=(pose.x, pose.y) if pose else None)

    def use(self, posterior: Posterior) -> Status:
        inc = self.incident
        room = inc.target_room
        assert room is not None
        if self.kind == "room_checked":
            inc.rooms_checked.append(room)
            inc.log("room_checked", room=room)
            inc.new_room(None, None)
            return Status.SUCCESS
        inc.rooms_skipped.append(room)
        inc.log("room_skipped", room=room)
        inc.new_room(None, None)
        # Fail the search step so that the next one starts from inference again.
        return Status.FAILURE


class StartIncident(WorldQuery):
    """A triggering sound was heard while idle: open an incident, reset the search."""

    def __init__(self, name: str = "StartIncident") -> None:
        super().__init__(name)
        self.bb.register_key(key=SENSORS_AUDIO_EVENT, access=Access.READ)
        self.bb.register_key(key=OUTCOME, access=Access.WRITE)

    def initialise(self) -> None:
        event: AudioEvent = self.bb.get(SENSORS_AUDIO_EVENT)
        inc = Incident(
            active=True,
            trigger=event,
            emergency_class=event.emergency_class,
            last_event_seq=event.seq,
            last_event_epoch=event.epoch,
        )
        inc.hear(event)
        self.bb.set(INCIDENT, inc)
        self.bb.set(OUTCOME, None)
        super().initialise()

    def request(self) -> WorldRequest:
        pose = self.pose()
        return WorldRequest(op="reset", robot=(pose.x, pose.y) if pose else None)


class QueueNewAudio(IncidentBehaviour):
    """During a search, a new triggering sound is queued for the world model (re-inference)."""

    def __init__(self, name: str = "QueueNewAudio") -> None:
        super().__init__(name, write=True, keys={SENSORS_AUDIO_EVENT: Access.READ})

    def update(self) -> Status:
        try:
            event: AudioEvent = self.bb.get(SENSORS_AUDIO_EVENT)
        except KeyError:
            return Status.FAILURE
        inc = self.incident
        if not is_new_event(event, inc):
            return Status.FAILURE
        take_event(event, inc)
        inc.hear(event)
        return Status.SUCCESS


class ReportOutcome(IncidentBehaviour):
    """Close the incident and publish its outcome (alert, all clear, budget, failure)."""

    def __init__(self, name: str, outcome: str) -> None:
        super().__init__(name, write=True, keys={OUTCOME: Access.WRITE, SENSORS_POSE: Access.READ})
        self.outcome = outcome
        self.session: zenoh.Session | None = None
        self.keys: Keys | None = None

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self.session = context.session
        self.keys = context.keys

    def update(self) -> Status:
        inc = self.incident
        try:
            pose: Pose | None = self.bb.get(SENSORS_POSE)
        except KeyError:
            pose = None
        message = ""
        if self.outcome == "failed" and inc.fatal:
            message = f"{inc.fatal['skill']}: {inc.fatal['code']}: {inc.fatal['message']}"
        elif isinstance(inc.found, CouldNotVerify):
            message = (
                f"{inc.found.reasoning}: {inc.unverified} view(s) unverified ({inc.found.why})"
            )
        elif inc.unverified:
            message = f"{inc.unverified} view(s) could not be verified"
        found = inc.found if self.outcome == "alert" else None
        msg = Outcome(
            outcome=self.outcome,  # type: ignore[arg-type]
            rooms_checked=list(inc.rooms_checked),
            steps=pose.step if pose is not None else 0,
            t=time.time(),
            alert_room=str(found.view_room or inc.target_room) if found is not None else None,
            emergency_class=found.emergency_class if found is not None else None,
            message=message,
        )
        inc.log("outcome", outcome=self.outcome, room=msg.alert_room, message=message)
        inc.active = False
        inc.reported = True
        self.bb.set(OUTCOME, msg)
        if self.session is not None and self.keys is not None:
            self.session.put(self.keys.outcome, msg.encode(), encoding=JSON)
        return Status.SUCCESS


class ReportDeaf(py_trees.behaviour.Behaviour):
    """The robot cannot hear: say so on ``health/tree`` (once per change) and hold.

    While the microphone is deaf there is nothing to listen for; the tree keeps
    this branch RUNNING, so an operator watching health sees why the robot is idle.
    """

    def __init__(self, name: str = "Report deaf") -> None:
        super().__init__(name)
        self.bb = self.attach_blackboard_client(name=name)
        self.bb.register_key(key=SENSORS_HEALTH, access=Access.READ)
        self.session: zenoh.Session | None = None
        self.keys: Keys | None = None
        self._reported = ""

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self.session = context.session
        self.keys = context.keys

    def initialise(self) -> None:
        self._reported = ""

    def update(self) -> Status:
        health: dict[str, Health] = self.bb.get(SENSORS_HEALTH)
        deaf = sorted(c for c, h in health.items() if h.state in ("deaf", "dead"))
        message = "cannot hear: " + ", ".join(
            f"{c} {health[c].state} ({health[c].message})" for c in deaf
        )
        if message != self._reported and self.session is not None and self.keys is not None:
            self.session.put(
                self.keys.health("tree"),
                Health(component="tree", state="degraded", t=time.time(), message=message).encode(),
                encoding=JSON,
            )
            self._reported = message
        self.feedback_message = message
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if (
            self._reported
            and self.session is not None
            and self.keys is not None
            and new_status == Status.INVALID
        ):
            self.session.put(
                self.keys.health("tree"),
                Health(
                    component="tree", state="ok", t=time.time(), message="hearing again"
                ).encode(),
                encoding=JSON,
            )
        self._reported = ""

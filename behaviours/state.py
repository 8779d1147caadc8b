"""The blackboard: its namespaces, and the incident record behaviours share.

Three namespaces: ``/sensors`` (written only by the gather branch and the
listen client), ``/world`` (the latest posterior) and ``/incident`` (the
response under way). The incident is one typed record rather than a dozen
loose keys so that every decision in a tick sees one consistent state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from interfaces.messages import AudioEvent, EmergencyClass, Point, Pose, VerifyResult

SENSORS_POSE = "/sensors/pose"
SENSORS_AUDIO_EVENT = "/sensors/audio_event"
SENSORS_HEALTH = "/sensors/health"
WORLD_POSTERIOR = "/world/posterior"
INCIDENT = "/incident/state"
OUTCOME = "/incident/outcome"


@dataclass(frozen=True)
class CouldNotVerify:
    """The finding of an incident whose views could not be verified: an alert of its own
    (``Alert.kind == "could_not_verify"``), with the best unverified view's image."""

    emergency_class: EmergencyClass | None
    view_room: str
    view_point: Point
    reasoning: str  # what the alert says: what was heard, where, and that it is unverified
    why: str  # why it could not be verified (the verifier's failure)
    image_jpeg_b64: str = ""
    confidence: float = 0.0
    kind: Literal["could_not_verify"] = "could_not_verify"


@dataclass
class Incident:
    """Everything the response subtree knows about the emergency it is handling."""

    active: bool = False
    trigger: AudioEvent | None = None  # the event that started it
    emergency_class: EmergencyClass | None = None
    pending_audio: list[AudioEvent] = field(
        default_factory=list
    )  # events not yet given to the world model
    last_event_seq: int = -1
    last_event_epoch: str = ""
    target_room: str | None = None
    target: tuple[float, float] | None = None
    arrived: bool = False
    skipped: bool = False
    scan_done_deg: float = 0.0
    legs: int = 0
    nav_failures: int = 0
    last_error_code: str = ""
    candidate: VerifyResult | None = None  # a positive verdict waiting for confirmation
    candidate_pose: Pose | None = None  # where the candidate was last seen from
    confirmations: int = 0
    # A confirmed emergency, or the views that could not be verified.
    found: VerifyResult | CouldNotVerify | None = None
    rooms_checked: list[str] = field(default_factory=list)
    rooms_skipped: list[str] = field(default_factory=list)
    all_cleared: bool = False
    budget_exhausted: bool = False
    fatal: dict[str, str] | None = (
        None  # {skill, code, message} of an error the tree cannot recover from
    )
    unverified: int = 0
    # The best view that could not be verified (with its image), for a "could not verify" alert.
    unverified_view: VerifyResult | None = None
    verify_calls: int = 0
    alert_id: str = ""
    reported: bool = False
    timeline: list[dict[str, Any]] = field(default_factory=list)

    def sound_room(self) -> str:
        """The room the sound most likely came from: the most probable in the first
        P(room | sound), else the room being searched."""
        for entry in self.timeline:
            rooms = entry.get("rooms") if entry.get("kind") == "posterior" else None
            if rooms:
                return str(max(rooms, key=lambda r: float(rooms[r])))
        return self.target_room or ""

    def could_not_verify(self) -> CouldNotVerify:
        """The finding of an incident whose views could not be verified: an alert of its own."""
        view = self.unverified_view
        label = self.trigger.label if self.trigger is not None else "a sound"
        room = self.sound_room() or (view.view_room if view is not None else None) or ""
        if view is not None:
            point: Point = view.view_point
        elif self.target is not None:
            point = self.target
        else:
            point = (0.0, 0.0)
        return CouldNotVerify(
            emergency_class=self.emergency_class,
            view_room=room or "unknown",
            view_point=point,
            reasoning=f"heard {label} from the {room or 'home'}, could not verify",
            why=(view.reasoning if view is not None else "") or "the verifier did not answer",
            image_jpeg_b64=view.image_jpeg_b64 if view is not None else "",
        )

    def log(self, kind: str, **data: Any) -> None:
        self.timeline.append({"kind": kind, **data})

    def hear(self, event: AudioEvent) -> None:
        """Queue a triggering sound for the world model and log it."""
        self.pending_audio.append(event)
        self.log(
            "heard",
            label=event.label,
            score=event.score,
            emergency_class=event.emergency_class,
            direction=event.direction,
            direction_sigma=event.direction_sigma,
            at=None if event.robot_pose is None else (event.robot_pose.x, event.robot_pose.y),
        )

    def new_room(self, room: str | None, target: tuple[float, float] | None) -> None:
        self.target_room = room
        self.target = target
        self.arrived = False
        self.skipped = False
        self.scan_done_deg = 0.0
        self.nav_failures = 0


def is_new_event(event: AudioEvent, incident: Incident) -> bool:
    """Whether ``event`` is not the one the incident last took in.

    Compared by identity (epoch, seq), not by order: a restarted publisher
    counts from 0 in a new epoch, and one forged huge seq must not make every
    later real event look old.
    """
    return (event.epoch, event.seq) != (incident.last_event_epoch, incident.last_event_seq)


def take_event(event: AudioEvent, incident: Incident) -> None:
    incident.last_event_seq = event.seq
    incident.last_event_epoch = event.epoch

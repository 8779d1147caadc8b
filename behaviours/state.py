"""The blackboard: its namespaces, and the incident record behaviours share.

Three namespaces: ``/sensors`` (written only by the gather branch and the
listen client), ``/world`` (the latest posterior) and ``/incident`` (the
response under way). The incident is one typed record rather than a dozen
loose keys so that every decision in a tick sees one consistent state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from interfaces.messages import AudioEvent, EmergencyClass, Pose, VerifyResult

SENSORS_POSE = "/sensors/pose"
SENSORS_AUDIO_EVENT = "/sensors/audio_event"
SENSORS_HEALTH = "/sensors/health"
WORLD_POSTERIOR = "/world/posterior"
INCIDENT = "/incident/state"
OUTCOME = "/incident/outcome"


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
    found: VerifyResult | None = None  # a confirmed emergency
    rooms_checked: list[str] = field(default_factory=list)
    rooms_skipped: list[str] = field(default_factory=list)
    all_cleared: bool = False
    budget_exhausted: bool = False
    fatal: dict[str, str] | None = (
        None  # {skill, code, message} of an error the tree cannot recover from
    )
    unverified: int = 0
    verify_calls: int = 0
    alert_id: str = ""
    reported: bool = False
    timeline: list[dict[str, Any]] = field(default_factory=list)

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

"""The blackboard: its namespaces, and the incident record behaviours share.

Three namespaces: ``/sensors`` (written only by the gather branch and the
listen client), ``/world`` (the latest posterior) and ``/incident`` (the
response under way). The incident is one typed record rather than a dozen
loose keys so that every decision in a tick sees one consistent state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from interfaces.messages import AudioEvent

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
    trigger: dict[str, Any] | None = None  # the AudioEvent that started it
    emergency_class: str = ""
    pending_audio: list[dict[str, Any]] = field(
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
    candidate: dict[str, Any] | None = None  # a positive verdict waiting for confirmation
    confirmations: int = 0
    found: dict[str, Any] | None = None  # a confirmed emergency
    rooms_checked: list[str] = field(default_factory=list)
    rooms_skipped: list[str] = field(default_factory=list)
    all_cleared: bool = False
    budget_exhausted: bool = False
    fatal: dict[str, str] | None = (
        None  # {skill, code, message} of an error the tree cannot recover from
    )
    unverified: int = 0
    # The best view that could not be verified (with its image), for a "could not verify" alert.
    unverified_view: dict[str, Any] | None = None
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

    def could_not_verify(self) -> dict[str, Any]:
        """The finding of an incident whose views could not be verified: an alert of its own."""
        view = self.unverified_view or {}
        label = str((self.trigger or {}).get("label", "a sound"))
        room = self.sound_room() or str(view.get("view_room") or "")
        return {
            **view,
            "outcome": "unverified",
            "kind": "could_not_verify",
            "emergency_class": self.emergency_class,
            "view_room": room or "unknown",
            "confidence": 0.0,
            "reasoning": f"heard {label} from the {room or 'home'}, could not verify",
            "why": str(view.get("reasoning") or "the verifier did not answer"),
        }

    def log(self, kind: str, **data: Any) -> None:
        self.timeline.append({"kind": kind, **data})

    def hear(self, event: Any) -> None:
        """Queue a triggering sound (an ``AudioEvent``) for the world model and log it."""
        self.pending_audio.append(event.to_dict())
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

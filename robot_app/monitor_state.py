"""What a monitor knows about one robot, fed message by message, shown by every view.

:class:`MonitorState` holds the latest of each kind of message a robot
publishes (tree snapshot, posterior, pose and path, health and liveliness of
every component, alerts and their acknowledgements, outcomes) plus the
incident's timeline. It is plain Python, filled from Zenoh callbacks under a
lock and read by the terminal view, the line printer and the web view, so all
three show the same thing. Each change bumps :attr:`MonitorState.version` and
wakes whoever waits in :meth:`MonitorState.wait_change` (the web view's
server-sent events).
"""

from __future__ import annotations

import base64
import binascii
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from interfaces.messages import (
    Alert,
    AlertAck,
    AudioEvent,
    BackendInfo,
    Health,
    Observation,
    Outcome,
    Pose,
    Posterior,
    TreeSnapshot,
)

# A path point is kept when the robot moved at least this far (m) or turned in place.
_PATH_STEP_M = 0.05
_PATH_MAX_POINTS = 20_000
_TIMELINE_MAX = 500


def clock(t: float) -> str:
    """Local wall-clock time with milliseconds, as every view prints it."""
    return time.strftime("%H:%M:%S", time.localtime(t)) + f".{int((t % 1) * 1000):03d}"


def when(_t: float) -> float:
    """The time a timeline line shows: when the monitor got the message.

    Messages carry their sender's clock (a simulation's is seconds since the
    episode began; a replay's is the recording's): arrival time keeps the
    timeline in one clock and in order. Alerts also show their own time.
    """
    return time.time()


def compass(rad: float) -> str:
    names = ["east", "north-east", "north", "north-west", "west", "south-west", "south"]
    names.append("south-east")
    return names[int(round(math.degrees(rad) / 45.0)) % 8]


@dataclass
class Entry:
    """One line of the incident's timeline."""

    t: float
    kind: str
    text: str
    # The message's fields for machine-readable output (alerts, outcomes).
    data: dict[str, Any] = field(default_factory=dict)

    def line(self) -> str:
        return f"{clock(self.t)} {self.kind:<8} {self.text}"


@dataclass
class Component:
    """Liveliness (a Zenoh token) and health (``health/<name>``) of one component."""

    name: str
    alive: bool | None = None  # None: no token seen (the component may not declare one)
    state: str = ""  # ok | degraded | deaf | dead, "" before its first health message
    message: str = ""
    t: float = 0.0


@dataclass
class AlertView:
    alert: Alert
    first_seen: float
    received: int = 1
    acked_by: str = ""
    acked_at: float | None = None
    image_path: str = ""
    # Why its origin could not be verified ("" when it was, or when nothing checks).
    unverified: str = ""

    @property
    def state(self) -> str:
        if self.acked_at:
            return f"acknowledged by {self.acked_by or 'a monitor'}"
        return f"UNVERIFIED ({self.unverified})" if self.unverified else "ACTIVE"

    def image_jpeg(self) -> bytes:
        if not self.alert.image_jpeg_b64:
            return b""
        try:
            return base64.b64decode(self.alert.image_jpeg_b64, validate=True)
        except (binascii.Error, ValueError):
            return b""


@dataclass
class MonitorState:
    robot_id: str = "robot"
    endpoint: str = ""
    components: dict[str, Component] = field(default_factory=dict)
    tree: TreeSnapshot | None = None
    posterior: Posterior | None = None
    pose: Pose | None = None
    path: list[tuple[float, float]] = field(default_factory=list)
    alerts: dict[str, AlertView] = field(default_factory=dict)
    outcomes: list[Outcome] = field(default_factory=list)
    timeline: list[Entry] = field(default_factory=list)
    info: BackendInfo | None = None
    malformed: int = 0
    version: int = 0
    # Called with each new timeline entry (the line printer), outside the lock.
    on_entry: Callable[[Entry], None] | None = None
    _cond: threading.Condition = field(default_factory=threading.Condition, repr=False)
    _last_rank: tuple[str, ...] = ()
    _done: set[str] = field(default_factory=set)  # rooms reported checked or skipped

    # --- feeding -----------------------------------------------------------------

    def _changed(self, *entries: Entry) -> None:
        """Record entries and wake waiters; the caller holds the lock."""
        for e in entries:
            self.timeline.append(e)
        del self.timeline[:-_TIMELINE_MAX]
        self.version += 1
        self._cond.notify_all()

    def _emit(self, entries: list[Entry]) -> None:
        if self.on_entry is not None:
            for e in entries:
                self.on_entry(e)

    def _component(self, name: str) -> Component:
        if name not in self.components:
            self.components[name] = Component(name)
        return self.components[name]

    def add_alive(self, name: str, up: bool, t: float | None = None) -> None:
        t = time.time() if t is None else t
        with self._cond:
            comp = self._component(name)
            was = comp.alive
            comp.alive = up
            entries = [] if was == up else [Entry(t, "alive", f"{name} {'up' if up else 'DOWN'}")]
            self._changed(*entries)
        self._emit(entries)

    def add_health(self, h: Health) -> None:
        with self._cond:
            comp = self._component(h.component)
            changed = (comp.state, comp.message) != (h.state, h.message)
            comp.state, comp.message, comp.t = h.state, h.message, h.t
            # Health repeats on a timer; only a change is worth a timeline line.
            text = f"{h.component}: {h.state}" + (f" ({h.message})" if h.message else "")
            entries = [Entry(when(h.t), "health", text)] if changed else []
            self._changed(*entries)
        self._emit(entries)

    def add_tree(self, snap: TreeSnapshot) -> None:
        with self._cond:
            if self.tree is None or snap.tick >= self.tree.tick or snap.tick < 10:
                self.tree = snap
            self._changed()

    def add_pose(self, pose: Pose) -> None:
        with self._cond:
            self.pose = pose
            last = self.path[-1] if self.path else None
            if last is None or math.hypot(pose.x - last[0], pose.y - last[1]) >= _PATH_STEP_M:
                self.path.append((pose.x, pose.y))
                del self.path[:-_PATH_MAX_POINTS]
            self._changed()

    def add_info(self, info: BackendInfo) -> None:
        with self._cond:
            self.info = info
            self._changed()

    def add_event(self, ev: AudioEvent) -> None:
        if ev.direction is not None:
            sigma = (
                f" ± {math.degrees(ev.direction_sigma):.0f}°"
                if ev.direction_sigma is not None
                else ""
            )
            direction = (
                f"; direction {math.degrees(ev.direction):.0f}°{sigma} ({compass(ev.direction)})"
            )
        else:
            direction = "; direction unknown"
        text = f"{ev.label!r} (score {ev.score:.2f}) → {ev.emergency_class}{direction}"
        entries = [Entry(when(ev.t), "heard", text)]
        with self._cond:
            self._changed(*entries)
        self._emit(entries)

    def add_posterior(self, post: Posterior) -> None:
        ranked = sorted(post.rooms.items(), key=lambda kv: -kv[1])
        with self._cond:
            self.posterior = post
            # A new incident starts with nothing checked: rooms can be reported again.
            self._done &= set(post.checked) | set(post.unreachable)
            # The world model republishes after every request: a line only when the
            # ranking or the next room to search changes, or a room was searched.
            entries = [
                self._room_done(post.t, room, "room_checked")
                for room in post.checked
                if room not in self._done
            ]
            entries += [
                self._room_done(post.t, room, "room_unreachable")
                for room in post.unreachable
                if room not in self._done
            ]
            rank = tuple(r for r, _ in ranked) + ("→", post.best or "")
            if rank != self._last_rank:
                self._last_rank = rank
                text = "P(room | sound): " + ", ".join(f"{r} {p:.2f}" for r, p in ranked[:5])
                if post.best:
                    text += f"; next to search: {post.best}"
                entries.append(Entry(when(post.t), "infer", text))
            self._changed(*entries)
        self._emit(entries)

    def _room_done(self, t: float, room: str, kind: str) -> Entry:
        self._done.add(room)
        if kind == "room_unreachable":
            return Entry(when(t), "skipped", f"{room} (unreachable)")
        return Entry(when(t), "cleared", room)

    def add_observation(self, obs: Observation) -> None:
        with self._cond:
            if obs.kind == "person_seen":
                entries = [Entry(when(obs.t), "seen", f"a person in the {obs.room}")]
            elif obs.room not in self._done:
                entries = [self._room_done(obs.t, obs.room, obs.kind)]
            else:
                entries = []
            self._changed(*entries)
        self._emit(entries)

    def add_alert(
        self, alert: Alert, now: float | None = None, image_path: str = "", unverified: str = ""
    ) -> AlertView:
        """Store an alert; the robot republishes it until acknowledged, so only the
        first copy makes a timeline line."""
        now = time.time() if now is None else now
        with self._cond:
            view = self.alerts.get(alert.alert_id)
            entries: list[Entry] = []
            if view is None:
                view = AlertView(alert, now, image_path=image_path, unverified=unverified)
                self.alerts[alert.alert_id] = view
                # Shown in full even when unverified (it may be real, from a robot
                # without a certificate), but flagged, and never acknowledged.
                flag = f"ALERT, not acknowledged: {unverified}: " if unverified else ""
                entries.append(
                    Entry(
                        when(alert.t),
                        "UNVERIFIED" if unverified else "ALERT",
                        f"{flag}{alert.emergency_class} in the {alert.room} at "
                        f"({alert.position[0]:.1f}, {alert.position[1]:.1f}), "
                        f"confidence {alert.confidence:.2f}: {alert.reasoning} "
                        f"[id {alert.alert_id}]",
                        {
                            "alert_id": alert.alert_id,
                            "robot_id": alert.robot_id,
                            "emergency_class": alert.emergency_class,
                            "room": alert.room,
                            "position": list(alert.position),
                            "confidence": alert.confidence,
                            "reasoning": alert.reasoning,
                            "alert_t": alert.t,
                            "image_saved": image_path,
                            "unverified": unverified,
                        },
                    )
                )
            else:
                view.received += 1
            self._changed(*entries)
        self._emit(entries)
        return view

    def add_ack(self, ack: AlertAck, t: float | None = None) -> None:
        t = time.time() if t is None else t
        with self._cond:
            view = self.alerts.get(ack.alert_id)
            entries: list[Entry] = []
            if view is not None and view.acked_at is None:
                view.acked_at, view.acked_by = t, ack.by
                entries.append(
                    Entry(t, "ack", f"alert {ack.alert_id} acknowledged by {ack.by or 'a monitor'}")
                )
            self._changed(*entries)
        self._emit(entries)

    def set_image_path(self, alert_id: str, path: str) -> None:
        with self._cond:
            if alert_id in self.alerts:
                self.alerts[alert_id].image_path = path
                self._changed()

    def add_outcome(self, out: Outcome) -> None:
        room = f" in the {out.alert_room}" if out.alert_room else ""
        checked = ", ".join(out.rooms_checked) or "none"
        text = f"{out.outcome.upper()}{room}; rooms checked: {checked}; steps {out.steps}"
        if out.message:
            text += f"; {out.message}"
        data = {
            "outcome": out.outcome,
            "alert_room": out.alert_room,
            "rooms_checked": list(out.rooms_checked),
            "steps": out.steps,
            "message": out.message,
        }
        entries = [Entry(when(out.t), "OUTCOME", text, data)]
        with self._cond:
            self.outcomes.append(out)
            self._changed(*entries)
        self._emit(entries)

    def add_malformed(self, key: str, error: str) -> None:
        entries = [Entry(time.time(), "dropped", f"malformed message on {key}: {error}")]
        with self._cond:
            self.malformed += 1
            self._changed(*entries)
        self._emit(entries)

    # --- reading -----------------------------------------------------------------

    def wait_change(self, seen: int, timeout: float) -> int:
        """Block until :attr:`version` differs from ``seen`` or ``timeout`` passes."""
        with self._cond:
            self._cond.wait_for(lambda: self.version != seen, timeout)
            return self.version

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def alert_image(self, alert_id: str) -> bytes:
        with self._cond:
            view = self.alerts.get(alert_id)
        return view.image_jpeg() if view is not None else b""

    def ranked_rooms(self) -> list[tuple[str, float]]:
        with self._cond:
            post = self.posterior
        return sorted(post.rooms.items(), key=lambda kv: -kv[1]) if post else []

    def to_json(self, path_points: int = 4000) -> dict[str, Any]:
        """Everything but the map and the images, for the web view (a few kB)."""
        with self._cond:
            post = self.posterior
            path = self.path
            if len(path) > path_points:  # thin out evenly, keep the newest point
                stride = math.ceil(len(path) / path_points)
                path = path[::stride] + [path[-1]]
            return {
                "version": self.version,
                "robot_id": self.robot_id,
                "endpoint": self.endpoint,
                "now": time.time(),
                "components": [
                    {
                        "name": c.name,
                        "alive": c.alive,
                        "state": c.state,
                        "message": c.message,
                        "t": c.t,
                    }
                    for c in sorted(self.components.values(), key=lambda c: c.name)
                ],
                "tree": None
                if self.tree is None
                else {"tick": self.tree.tick, "t": self.tree.t, "text": self.tree.ascii},
                "posterior": None
                if post is None
                else {
                    "rooms": dict(sorted(post.rooms.items(), key=lambda kv: -kv[1])),
                    "checked": list(post.checked),
                    "unreachable": list(post.unreachable),
                    "next": post.best,
                    "t": post.t,
                },
                "pose": None
                if self.pose is None
                else {
                    "x": self.pose.x,
                    "y": self.pose.y,
                    "yaw": self.pose.yaw,
                    "t": self.pose.t,
                    "step": self.pose.step,
                },
                "path": [[round(x, 3), round(y, 3)] for x, y in path],
                "alerts": [
                    {
                        "alert_id": v.alert.alert_id,
                        "emergency_class": v.alert.emergency_class,
                        "room": v.alert.room,
                        "position": list(v.alert.position),
                        "confidence": v.alert.confidence,
                        "reasoning": v.alert.reasoning,
                        "t": v.alert.t,
                        "clock": clock(v.alert.t),
                        "state": v.state,
                        "acked": v.acked_at is not None,
                        "unverified": v.unverified,
                        "has_image": bool(v.alert.image_jpeg_b64),
                        "received": v.received,
                    }
                    for v in self.alerts.values()
                ],
                "outcomes": [
                    {
                        "outcome": o.outcome,
                        "room": o.alert_room,
                        "rooms_checked": list(o.rooms_checked),
                        "steps": o.steps,
                        "message": o.message,
                        "t": o.t,
                    }
                    for o in self.outcomes
                ],
                "timeline": [
                    {"t": e.t, "clock": clock(e.t), "kind": e.kind, "text": e.text}
                    for e in self.timeline[-200:]
                ],
                "has_map": self.info is not None,
                "malformed": self.malformed,
            }

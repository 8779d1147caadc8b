"""Scripted skills and world model served over real Zenoh, for tick-by-tick tests of the tree.

In the spirit of the py_trees_ros tutorials' mock robot: every skill is the
real :class:`interfaces.action.ActionServer` (goals, acks, results, cancels,
liveliness over one embedded Zenoh session), but its handler plays a script
instead of driving a robot. The world model is a queryable holding the real
``alive/world_model`` token and answering :class:`WorldRequest` from a small
ranked list of rooms; it takes audio events from ``event/audio`` as the real
one does. Tests tick the real tree and assert the goals it sent and its outcome.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import py_trees
import zenoh

from behaviours.context import TreeContext
from behaviours.settings import TreeSettings
from interfaces.action import ActionServer, GoalContext, SkillFailure
from interfaces.keys import Keys
from interfaces.messages import (
    ALERT,
    LISTEN,
    NAVIGATE,
    SCAN,
    VERIFY,
    AudioEvent,
    BackendInfo,
    EmergencyClass,
    Message,
    Outcome,
    Pose,
    Posterior,
    SkillSpec,
    WorldRequest,
    decode,
)
from interfaces.session import JSON, ZenohSettings, on_zenoh_thread, open_session, payload_bytes
from robot_app.runner import TreeRunner
from world_model.maps import GridMap, encode_grid

Reply = dict[str, Any] | SkillFailure

SETTINGS = TreeSettings(
    setup_timeout_s=3.0,
    skill_timeout_s=5.0,
    leg_steps=10,
    scan_leg_deg=180.0,  # two slices per room: short scripts
    listen_every_legs=1,
    confirm_mode="count",  # two agreeing views: short scripts (sequential has its tests)
    confirm_views=2,
)


def sound(seq: int, label: str = "Thump, thud", eclass: str = "fall") -> AudioEvent:
    return AudioEvent(
        label=label,
        score=0.9,
        emergency_class=EmergencyClass.parse(eclass),
        t=float(seq),
        window_start=float(seq) - 4.0,
        direction=0.5,
        direction_sigma=0.2,
        robot_pose=Pose(x=0.0, y=0.0, yaw=0.0, step=seq),
        seq=seq,
    )


def seen(eclass: str = "fall", room: str = "office", confidence: float = 0.9) -> dict[str, Any]:
    """A positive verify result looking at (3, 0) from the origin."""
    return {
        "outcome": "emergency",
        "emergency_class": eclass,
        "confidence": confidence,
        "reasoning": f"{eclass} seen",
        "view_room": room,
        "view_point": [3.0, 0.0],
        "pose": {"x": 0.0, "y": 0.0, "yaw": 0.0},
    }


NOTHING: dict[str, Any] = {
    "outcome": "no_emergency",
    "reasoning": "nothing",
    "view_point": [3.0, 0.0],
    "pose": {"x": 0.0, "y": 0.0, "yaw": 0.0},
}

SPECS: dict[str, SkillSpec[Any, Any]] = {s.name: s for s in (LISTEN, NAVIGATE, SCAN, VERIFY, ALERT)}


@dataclass
class Sent:
    skill: str
    params: dict[str, Any]


class ScriptedSkills:
    """``listen``, ``navigate``, ``scan``, ``verify``, ``alert``: each plays its script.

    ``script[skill]`` is a list of replies taken in order (a dict is a success's
    data, a :class:`SkillFailure` a typed failure); when it runs out the skill
    gives its default. Every goal received is recorded in ``sent``.
    """

    DEFAULTS: dict[str, Reply] = {
        "listen": {"event": None},
        "navigate": {"arrived": True, "steps": 1, "pose": {"x": 0.0, "y": 0.0, "yaw": 0.0}},
        "scan": {"turns": 1},
        "verify": NOTHING,
        "alert": {"alert_id": "alert-1"},
    }

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.session = session
        self.keys = keys
        self.script: dict[str, list[Reply]] = {s: [] for s in self.DEFAULTS}
        self.sent: list[Sent] = []
        self.step = 0
        # A skill named here does not finish its goals until the event is set (or cancelled).
        self.hold: dict[str, threading.Event] = {}
        self.cancelled: list[str] = []
        # Listening takes a moment, as a real window does (an idle tree would otherwise spin).
        self.listen_s = 0.02
        self._lock = threading.Lock()
        self._event_pub = session.declare_publisher(keys.audio_event, encoding=JSON)
        self._pose_pub = session.declare_publisher(keys.pose, encoding=JSON)
        self.servers = {
            s: ActionServer(session, keys, SPECS[s], self._handler(s)) for s in self.DEFAULTS
        }

    def _handler(self, skill: str) -> Callable[[Message, GoalContext], Message]:
        result_type = SPECS[skill].result

        def execute(goal: Message, ctx: GoalContext) -> Message:
            with self._lock:
                # Recorded as the wire sees it (JSON), so tests read plain values.
                self.sent.append(Sent(skill, goal.model_dump(mode="json", exclude={"schema_"})))
                reply = self.script[skill].pop(0) if self.script[skill] else self.DEFAULTS[skill]
                self.step += 1
                step = self.step
            hold = self.hold.get(skill)
            if hold is None and skill == "listen":
                hold = threading.Event()
                hold.wait(self.listen_s)
                hold.set()
            try:
                while hold is not None and not hold.wait(0.01):
                    ctx.check()  # a held goal ends only when cancelled (or released)
            except SkillFailure:
                with self._lock:
                    self.cancelled.append(skill)
                raise
            # Like a backend: the pose after the step, then (perception) the sound heard.
            self._pose_pub.put(Pose(x=0.0, y=0.0, yaw=0.0, step=step).encode())
            if isinstance(reply, SkillFailure):
                raise reply
            event = reply.get("event")
            if isinstance(event, AudioEvent):
                self._event_pub.put(event.encode())
                reply = {**reply, "event": event.model_dump(mode="json")}
            default = self.DEFAULTS[skill]
            # A scripted reply names what it changes; the rest is the skill's default.
            base = default if isinstance(default, dict) else {}
            result: Message = result_type.model_validate({**base, **reply}, strict=False)
            return result

        return execute

    def goals(self, skill: str | None = None) -> list[Sent]:
        with self._lock:
            return [s for s in self.sent if skill is None or s.skill == skill]

    def close(self) -> None:
        for h in self.hold.values():
            h.set()
        for server in self.servers.values():
            server.close()
        self._event_pub.undeclare()  # type: ignore[no-untyped-call]
        self._pose_pub.undeclare()  # type: ignore[no-untyped-call]


@dataclass
class ScriptedWorld:
    """A world model that ranks rooms by a list; a room's target None means no way in.

    ``after_audio[seq]``: the ranking once the sound with that seq arrived on ``event/audio``.
    """

    session: zenoh.Session
    keys: Keys
    ranking: list[str]
    targets: dict[str, tuple[float, float] | None]
    after_audio: dict[int, list[str]] = field(default_factory=dict)
    requests: list[WorldRequest] = field(default_factory=list)
    checked: list[str] = field(default_factory=list)
    unreachable: list[str] = field(default_factory=list)
    heard: list[int] = field(default_factory=list)
    # A hung world model: queries arrive but are never answered.
    silent: bool = False
    # The answer to a "scan" request: how far to turn (None: a full turn).
    scan_deg: float | None = None
    # Whether it says it uses the empty looks' views (glimpses, partial scans).
    tracks_views: bool = True

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._entities: list[Any] = [
            self.session.declare_queryable(self.keys.world_query, on_zenoh_thread(self._on_query)),
            self.session.declare_subscriber(self.keys.audio_event, on_zenoh_thread(self._on_audio)),
        ]
        self.token: zenoh.LivelinessToken | None = self.session.liveliness().declare_token(
            self.keys.alive("world_model")
        )

    def _on_audio(self, sample: zenoh.Sample) -> None:
        event = decode(AudioEvent, payload_bytes(sample))
        with self._lock:
            self.heard.append(event.seq)
            if event.seq in self.after_audio:
                self.ranking = list(self.after_audio[event.seq])

    def _on_query(self, query: zenoh.Query) -> None:
        req = decode(WorldRequest, payload_bytes(query))
        with self._lock:
            self.requests.append(req)
            if self.silent:
                return
            if req.op == "observe" and req.observation is not None:
                obs = req.observation
                if obs.kind == "room_checked":
                    self.checked.append(obs.room)
                elif obs.kind == "room_unreachable":
                    self.unreachable.append(obs.room)
            open_rooms = [r for r in self.ranking if r not in self.checked + self.unreachable]
            best = open_rooms[0] if open_rooms else None
            post = Posterior(
                rooms={r: 1.0 / len(self.ranking) for r in self.ranking},
                checked=list(self.checked),
                unreachable=list(self.unreachable),
                best=best,
                t=time.time(),
                target=self.targets.get(best) if best is not None else None,
                scan_deg=self.scan_deg if req.op == "scan" else None,
                tracks_views=self.tracks_views,
            )
        query.reply(query.key_expr, post.encode(), encoding=JSON)

    def observations(self, kind: str) -> list[str]:
        with self._lock:
            return [
                r.observation.room
                for r in self.requests
                if r.op == "observe" and r.observation is not None and r.observation.kind == kind
            ]

    def vanish(self) -> None:
        """The world model's process dies: its token goes, its queries go unanswered."""
        if self.token is not None:
            self.token.undeclare()  # type: ignore[no-untyped-call]
            self.token = None

    def come_back(self) -> None:
        """Restarted: a new token, queries answered again."""
        with self._lock:
            self.silent = False
        if self.token is None:
            self.token = self.session.liveliness().declare_token(self.keys.alive("world_model"))

    def close(self) -> None:
        self.vanish()
        for e in self._entities:
            e.undeclare()


class Rig:
    """The real tree over one embedded session, with scripted skills and world model."""

    def __init__(
        self,
        ranking: list[str],
        targets: dict[str, tuple[float, float] | None] | None = None,
        settings: TreeSettings = SETTINGS,
        state_dir: Any = None,
        floor: GridMap | None = None,
    ) -> None:
        py_trees.blackboard.Blackboard.clear()
        self.session = open_session(ZenohSettings())
        self.keys = Keys()
        # The backend's body and map, for the confirming moves that choose where to stand.
        self._info: zenoh.Queryable[None] | None = None
        if floor is not None:
            info = BackendInfo(
                kind="sim",
                robot_radius=0.25,
                turn_deg=15.0,
                forward_m=0.15,
                hfov_deg=90.0,
                step_budget=500,
                room_types=list(floor.room_ids),
                episode_id="rig",
                **encode_grid(floor),  # type: ignore[arg-type]
            ).encode()

            def answer(query: zenoh.Query) -> None:
                query.reply(query.key_expr, info, encoding=JSON)

            self._info = self.session.declare_queryable(
                self.keys.backend_info, on_zenoh_thread(answer)
            )
        self.skills = ScriptedSkills(self.session, self.keys)
        self.world = ScriptedWorld(
            self.session,
            self.keys,
            list(ranking),
            targets
            if targets is not None
            else {r: (float(i + 1), 0.0) for i, r in enumerate(ranking)},
        )
        self.context = TreeContext(self.session, self.keys, settings)
        self.state_dir = state_dir
        self.runner = TreeRunner(self.context, state_dir=state_dir)
        self.runner.setup()

    def tick_until(
        self, done: Callable[[], bool], timeout_s: float = 10.0, max_ticks: int = 2000
    ) -> int:
        """Tick (waiting for whatever the tree waits on) until ``done()``; the ticks taken."""
        end = time.monotonic() + timeout_s
        for n in range(1, max_ticks + 1):
            self.runner.tick()
            if done():
                return n
            if time.monotonic() > end:
                break
            if self.runner.waiting():
                self.context.wake.wait(0.05)
        goals = [(s.skill, s.params) for s in self.skills.goals()]
        raise AssertionError(
            f"not done after {n} ticks; goals {goals}; "
            f"timeline {[e['kind'] for e in self.runner.incident.timeline]}"
        )

    def outcome(self, timeout_s: float = 10.0) -> Outcome:
        self.tick_until(lambda: self.runner.outcome is not None, timeout_s)
        out = self.runner.outcome
        assert out is not None
        return out

    def kinds(self) -> list[str]:
        return [e["kind"] for e in self.runner.incident.timeline]

    def close(self) -> None:
        self.runner.shutdown()
        self.context.close()
        self.skills.close()
        self.world.close()
        if self._info is not None:
            self._info.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]

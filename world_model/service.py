"""The world model as a Zenoh service: the P-DSG and the source-room inference.

``world/query`` answers :class:`WorldRequest` queries with a :class:`Posterior`
(or the graph as JSON for ``op="graph"``). Observations reach it straight
from their source, each by one route: audio events from perception on
``event/audio`` (with the pose the robot had when it heard them), the robot's
pose from the backend on ``state/pose``, and observations (a room checked,
unreachable) on ``world/observation`` or in an ``observe`` request. A change
of the posterior is published on ``world/posterior`` while a monitor listens.

Audio events are applied as they arrive, in order. ``reset`` (a new incident)
starts again from the prior and re-applies the incident's trigger (named by
``audio_epoch`` and ``audio_seq``) and what arrived after it: they came in
before the tree could ask. A world model started again mid-incident heard none
of it: the tree's reset then carries the incident's ``sounds`` and
``observations`` (rooms checked, unreachable), and it goes on from there.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from collections.abc import Callable

import zenoh

from interfaces.keys import Keys
from interfaces.messages import (
    AudioEvent,
    Observation,
    Pose,
    Posterior,
    SchemaError,
    WorldRequest,
    decode,
)
from interfaces.session import (
    JSON,
    DropCounter,
    RateLimitedLog,
    declare_queryable,
    on_zenoh_thread,
    payload_bytes,
    safe_handler,
    undeclare,
)
from interfaces.validation import clip, excerpt
from world_model.inference import AudioObservation, SourceInference

log = logging.getLogger(__name__)

# Audio events kept for a reset to re-apply (an incident's trigger and what followed).
AUDIO_KEPT = 64


class WorldModelService:
    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        inference: SourceInference,
        mode: str = "",
        person_prior: Callable[[], dict[str, float] | None] | None = None,
        on_observation: Callable[[Observation], None] | None = None,
    ) -> None:
        self.session = session
        self.keys = keys
        self.inference = inference
        self.mode = mode
        self.dropped = DropCounter()
        self._log = RateLimitedLog(log)
        self._lock = threading.Lock()
        self._robot: tuple[float, float] | None = None
        self._yaw: float | None = None
        self._audio: deque[AudioEvent] = deque(maxlen=AUDIO_KEPT)
        # P(Ag | r) learned from the routine, taken afresh when an incident starts.
        self._person_prior = person_prior
        # Observations also go here (the routine database records checked rooms).
        self._on_observation_hook = on_observation
        self._pub = session.declare_publisher(keys.world_posterior, encoding=JSON)
        # Direct handlers: in one process a put reaches the world model before the
        # publisher's next step, so a query after it sees it (same episode, same answers).
        self._entities: list[object] = [
            declare_queryable(session, keys.world_query, self._on_query),
            session.declare_subscriber(
                keys.world_observation,
                on_zenoh_thread(
                    safe_handler(
                        lambda s: decode(Observation, payload_bytes(s)),
                        self._on_observation,
                        "world model",
                        self.dropped,
                    )
                ),
            ),
            session.declare_subscriber(
                keys.audio_event,
                on_zenoh_thread(
                    safe_handler(
                        lambda s: decode(AudioEvent, payload_bytes(s)),
                        self._on_audio,
                        "world model",
                        self.dropped,
                    )
                ),
            ),
            session.declare_subscriber(
                keys.pose,
                on_zenoh_thread(
                    safe_handler(
                        lambda s: decode(Pose, payload_bytes(s)),
                        self._on_pose,
                        "world model",
                        self.dropped,
                    )
                ),
            ),
            session.liveliness().declare_token(keys.alive("world_model")),
            self._pub,
        ]

    def posterior_message(self, scan: bool = False) -> Posterior:
        inf = self.inference
        post = inf.posterior()
        best = inf.next_room(self._robot, self._yaw)
        target = (
            inf.target_of(best, self._robot)
            if best is not None and self._robot is not None
            else None
        )
        scan_deg = (
            inf.scan_plan(best, self._robot, self._yaw)
            if scan and best is not None and self._robot is not None and self._yaw is not None
            else None
        )
        return Posterior(
            rooms={r: float(p) for r, p in zip(inf.room_ids, post, strict=True)},
            checked=[r for r, c in zip(inf.room_ids, inf.checked, strict=True) if c],
            unreachable=[r for r, u in zip(inf.room_ids, inf.unreachable, strict=True) if u],
            best=best,
            t=time.time(),
            grounding=inf.grounding,
            mode=self.mode,
            target=target,
            scan_deg=scan_deg,
            tracks_views=inf.options.tracks_views,
        )

    def _on_pose(self, pose: Pose) -> None:
        with self._lock:
            self._robot = (pose.x, pose.y)
            self._yaw = pose.yaw

    def _on_audio(self, event: AudioEvent) -> None:
        with self._lock:
            self._audio.append(event)
            self._observe_audio(event)
            msg = self.posterior_message() if self._watched() else None
        self._publish(msg)

    def _observe_audio(self, ev: AudioEvent) -> None:
        # The direction was heard where the robot was when it listened.
        xy = (ev.robot_pose.x, ev.robot_pose.y) if ev.robot_pose is not None else self._robot
        direction = ev.direction
        if xy is None and direction is not None:
            log.warning("world model: %r has a direction but no pose: direction unused", ev.label)
            direction = None
        self.inference.observe_audio(
            AudioObservation(ev.emergency_class, xy or (0.0, 0.0), direction, ev.direction_sigma)
        )

    def handle(self, req: WorldRequest) -> Posterior:
        with self._lock:
            if self._robot is None and req.robot is not None:
                # Before the first pose arrives (the backend started after us).
                self._robot = (req.robot[0], req.robot[1])
            if req.op == "scan" and req.robot is not None and req.yaw is not None:
                # The pose the scan starts from, as the tree saw it.
                self._robot, self._yaw = (req.robot[0], req.robot[1]), req.yaw
            changed = req.op not in ("posterior", "scan")
            if req.op == "reset":
                self._refresh_prior()
                self.inference.reset()
                # Sounds of the incident this world model did not hear (it restarted since)
                # came before everything it did hear.
                heard = {(e.epoch, e.seq) for e in self._audio}
                told = [e for e in req.sounds if (e.epoch, e.seq) not in heard]
                audio = [*told, *self._audio]
                # By arrival from the trigger on: seqs restart with a new epoch.
                ids = [(e.epoch, e.seq) for e in audio]
                trigger = (req.audio_epoch, req.audio_seq)
                kept = audio[ids.index(trigger) :] if trigger in ids else []
                self._audio = deque(kept, maxlen=AUDIO_KEPT)
                for ev in kept:
                    self._observe_audio(ev)
                for obs in req.observations:
                    self._apply(obs, record=False)  # recorded when they first happened
            elif req.op == "observe":
                if req.observation is None:
                    raise SchemaError("world_request/1: observation: required for observe")
                self._apply(req.observation)
            msg = self.posterior_message(scan=req.op == "scan")
        if changed and self._watched():
            self._publish(msg)
        return msg

    def _watched(self) -> bool:
        return bool(self._pub.matching_status.matching)  # type: ignore[attr-defined]

    def _publish(self, msg: Posterior | None) -> None:
        if msg is None:
            return
        try:
            self._pub.put(msg.encode())
        except zenoh.ZError:
            log.debug("world model: posterior not published (closing)")

    def _refresh_prior(self) -> None:
        if self._person_prior is None:
            return
        try:
            probs = self._person_prior()
        except Exception as exc:  # the routine is a help, never a reason to stop responding
            log.warning("world model: learned routine unavailable: %s", exc)
            return
        if probs:
            person = self.inference.graph.person()
            person.room_probs = {r: float(probs.get(r, 0.0)) for r in person.room_probs}
            person.normalise()

    def _apply(self, obs: Observation, record: bool = True) -> None:
        if obs.room not in self.inference.room_ids:
            raise SchemaError(f"world_observation/1: room: unknown room {excerpt(obs.room)}")
        if record and self._on_observation_hook is not None:
            try:
                self._on_observation_hook(obs)
            except Exception as exc:  # recording must not change the response
                log.warning("world model: observation not recorded: %s", clip(str(exc)))
        if obs.kind == "room_checked":
            self.inference.room_checked(obs.room, obs.coverage, self._robot)
        elif obs.kind == "room_unreachable":
            self.inference.room_unreachable(obs.room)
        elif obs.kind == "viewed" and obs.position is not None and obs.yaw is not None:
            self.inference.view_seen((obs.position[0], obs.position[1]), obs.yaw)

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            req = decode(WorldRequest, payload_bytes(query))
            if req.op == "graph":
                query.reply(
                    query.key_expr,
                    json.dumps(self.inference.graph.to_json()).encode(),
                    encoding=JSON,
                )
                return
            msg = self.handle(req)
        except SchemaError as exc:
            self.dropped.add(str(exc))
            query.reply_err(str(exc).encode())
            self._log.warning("world model: bad request", str(exc))
            return
        query.reply(query.key_expr, msg.encode(), encoding=JSON)

    def _on_observation(self, obs: Observation) -> None:
        try:
            with self._lock:
                self._apply(obs)
                msg = self.posterior_message() if self._watched() else None
        except SchemaError as exc:
            self.dropped.add(str(exc))
            self._log.warning("world model: dropped observation", str(exc))
            return
        self._publish(msg)

    def close(self) -> None:
        with self._lock:
            undeclare(*self._entities)

"""The world model as a Zenoh service: the P-DSG and the source-room inference.

``world/query`` answers :class:`WorldRequest` queries with a :class:`Posterior`
(or the graph as JSON for ``op="graph"``); ``world/observation`` takes
observations from any component; every change is published on
``world/posterior`` for monitors.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable

import zenoh

from interfaces.keys import Keys
from interfaces.messages import (
    Observation,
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
    payload_bytes,
    safe_handler,
    undeclare,
)
from interfaces.validation import clip, excerpt
from world_model.inference import AudioObservation, SourceInference

log = logging.getLogger(__name__)


class WorldModelService:
    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        inference: SourceInference,
        mode: str = "",
        robot_position: Callable[[], tuple[float, float]] | None = None,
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
        # Where the robot is, asked of the backend at each request: a pose a
        # client copied earlier may be a step old, and decisions must not depend
        # on message timing (the same episode must give the same trajectory).
        self._robot_position = robot_position
        # P(Ag | r) learned from the routine, taken afresh when an incident starts.
        self._person_prior = person_prior
        # Observations also go here (the routine database records checked rooms).
        self._on_observation_hook = on_observation
        self._pub = session.declare_publisher(keys.world_posterior, encoding=JSON)
        self._entities: list[object] = [
            declare_queryable(session, keys.world_query, self._on_query),
            session.declare_subscriber(
                keys.world_observation,
                safe_handler(
                    lambda s: decode(Observation, payload_bytes(s)),
                    self._on_observation,
                    "world model",
                    self.dropped,
                ),
            ),
            session.liveliness().declare_token(keys.alive("world_model")),
            self._pub,
        ]

    def posterior_message(self) -> Posterior:
        inf = self.inference
        post = inf.posterior()
        best = inf.next_room(self._robot)
        target = (
            inf.target_of(best, self._robot)
            if best is not None and self._robot is not None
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
        )

    def handle(self, req: WorldRequest) -> Posterior:
        with self._lock:
            if self._robot_position is not None:
                try:
                    self._robot = self._robot_position()
                except Exception as exc:  # the backend is another process: fall back to the request
                    self._log.warning("world model: robot position unavailable", str(exc))
                    if req.robot is not None:
                        self._robot = (req.robot[0], req.robot[1])
            elif req.robot is not None:
                self._robot = (req.robot[0], req.robot[1])
            if req.op == "reset":
                self._refresh_prior()
                self.inference.reset()
            elif req.op == "observe_audio":
                if req.event is None:
                    raise SchemaError("world_request/1: event: required for observe_audio")
                ev = req.event
                # The direction was heard where the robot was when it listened.
                xy = self._robot
                if ev.robot_pose is not None:
                    xy = (ev.robot_pose.x, ev.robot_pose.y)
                if xy is None:
                    raise SchemaError(
                        "world_request/1: robot: the robot position is needed to use a direction"
                    )
                self.inference.observe_audio(
                    AudioObservation(ev.emergency_class, xy, ev.direction, ev.direction_sigma)
                )
            elif req.op == "observe":
                if req.observation is None:
                    raise SchemaError("world_request/1: observation: required for observe")
                self._apply(req.observation)
            msg = self.posterior_message()
        self._publish(msg)
        return msg

    def _publish(self, msg: Posterior) -> None:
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

    def _apply(self, obs: Observation) -> None:
        if obs.room not in self.inference.room_ids:
            raise SchemaError(f"world_observation/1: room: unknown room {excerpt(obs.room)}")
        if self._on_observation_hook is not None:
            try:
                self._on_observation_hook(obs)
            except Exception as exc:  # recording must not change the response
                log.warning("world model: observation not recorded: %s", clip(str(exc)))
        if obs.kind == "room_checked":
            self.inference.room_checked(obs.room, obs.coverage, self._robot)
        elif obs.kind == "room_unreachable":
            self.inference.room_unreachable(obs.room)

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
                msg = self.posterior_message()
        except SchemaError as exc:
            self.dropped.add(str(exc))
            self._log.warning("world model: dropped observation", str(exc))
            return
        self._publish(msg)

    def close(self) -> None:
        with self._lock:
            undeclare(*self._entities)

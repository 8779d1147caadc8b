"""The simulator as a backend: it serves exactly the robot's keys and payloads.

Queryables ``backend/info``, ``backend/step`` and ``backend/capture`` are what a
real robot's driver serves too; ``sim/privileged/verify`` is the simulator's
ground-truth verifier, under a key that says it is privileged (as is
``sim/privileged/semantic``, the ground-truth semantic view exploration uses). The pose is
published after every step and the audio window after every ``listen``.
"""

from __future__ import annotations

import base64
import logging
import threading

import zenoh

from interfaces.keys import Keys
from interfaces.messages import (
    BackendInfo,
    SchemaError,
    SemanticFrame,
    SimVerdict,
    StepReply,
    StepRequest,
    decode,
    encode_audio,
)
from interfaces.session import JSON, DropCounter, declare_queryable, payload_bytes, undeclare
from sim_backend import camera
from sim_backend.world import SimWorld
from world_model.maps import encode_grid

log = logging.getLogger(__name__)


class SimBackendServer:
    def __init__(self, session: zenoh.Session, keys: Keys, world: SimWorld) -> None:
        self.session = session
        self.keys = keys
        self.world = world
        self.dropped = DropCounter()
        # Zenoh may call queryables from several threads; the world is stepped by one at a time.
        self._lock = threading.Lock()
        self._pose_pub = session.declare_publisher(keys.pose, encoding=JSON)
        self._audio_pub = session.declare_publisher(keys.audio)
        self._entities = [
            declare_queryable(session, keys.backend_info, self._on_info, direct=True),
            declare_queryable(session, keys.backend_step, self._on_step, direct=True),
            declare_queryable(session, keys.backend_pose, self._on_pose, direct=True),
            declare_queryable(session, keys.backend_capture, self._on_capture),
            declare_queryable(session, keys.sim_verify, self._on_verify, direct=True),
            declare_queryable(session, keys.sim_semantic, self._on_semantic),
            session.liveliness().declare_token(keys.alive("backend")),
            self._pose_pub,
            self._audio_pub,
        ]
        self._info = self._build_info()

    def _build_info(self) -> BackendInfo:
        w = self.world
        s = w.settings
        ep = w.episode
        return BackendInfo(
            kind="sim",
            robot_radius=s.robot_radius,
            turn_deg=s.turn_deg,
            forward_m=s.forward_m,
            hfov_deg=s.hfov_deg,
            step_budget=ep.step_budget,
            room_types=[r.type for r in w.scene.rooms],
            heatmap=dict(ep.heatmap),
            hour=ep.hour,
            episode_id=ep.id,
            **encode_grid(w.grid),  # type: ignore[arg-type]
        )

    def _on_info(self, query: zenoh.Query) -> None:
        query.reply(query.key_expr, self._info.encode(), encoding=JSON)

    def _on_step(self, query: zenoh.Query) -> None:
        try:
            req = decode(StepRequest, payload_bytes(query))
        except SchemaError as exc:
            self.dropped.add(str(exc))
            raise  # answered with an error reply, logged rate-limited
        with self._lock:
            reply: StepReply = self.world.step(req.action)
            pose = reply.pose
            audio = self.world.listen() if req.action == "listen" and not reply.error else None
        self._pose_pub.put(pose.encode())
        if audio is not None:
            payload, attachment = encode_audio(audio[0], audio[1])
            self._audio_pub.put(payload, attachment=attachment)
        query.reply(query.key_expr, reply.encode(), encoding=JSON)

    def _on_pose(self, query: zenoh.Query) -> None:
        with self._lock:
            pose = self.world.pose()
        query.reply(query.key_expr, pose.encode(), encoding=JSON)

    def _on_capture(self, query: zenoh.Query) -> None:
        with self._lock:
            jpeg, header = self.world.capture()
        query.reply(query.key_expr, jpeg, attachment=header.encode())

    def _on_verify(self, query: zenoh.Query) -> None:
        with self._lock:
            v = self.world.verify()
        msg = SimVerdict(
            emergency=v.emergency,
            emergency_class=v.emergency_class,
            confidence=v.confidence,
            reasoning=v.reasoning,
            where=v.where,
        )
        query.reply(query.key_expr, msg.encode(), encoding=JSON)

    def _on_semantic(self, query: zenoh.Query) -> None:
        with self._lock:
            w = self.world
            frame = camera.render(w.scene, w.grid, (w.x, w.y, w.yaw), [w.source_item], w.camera)
            pose = w.pose()
        objects = {k: v for k, v in frame.labels.items() if k >= camera.FIRST_ITEM_ID}
        cam = w.camera
        msg = SemanticFrame(
            width=cam.width,
            height=cam.height,
            hfov_deg=cam.hfov_deg,
            pitch_deg=cam.pitch_deg,
            eye_height=cam.eye_height,
            max_range=cam.max_range,
            pose=pose,
            semantic_b64=base64.b64encode(frame.semantic.astype("<i2").tobytes()).decode(),
            depth_b64=base64.b64encode(frame.depth.astype("<f4").tobytes()).decode(),
            labels={str(k): v for k, v in objects.items()},
            categories={str(k): frame.categories[k] for k in objects},
        )
        query.reply(query.key_expr, msg.encode(), encoding=JSON)

    def close(self) -> None:
        undeclare(*self._entities)

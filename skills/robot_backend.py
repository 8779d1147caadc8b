"""The backend of the robot composition: a real base, a real camera, the stored map.

Skills act through the :class:`~interfaces.backend.Backend` interface. On the
robot it is served in this process from three sources, with no simulator:

- the base driver contract (``interfaces/base_driver.py``): the pose is the
  latest odometry; the navigate and scan skills drive the base continuously
  through :class:`~skills.path_follower.PathFollower` (``continuous`` is set);
- ``sensor/camera``: ``capture()`` is the newest frame the camera published;
- the home's maps from the state directory (``world_model/home_map.py``).

``step()`` still takes the research's discrete actions (turn 15°, forward
0.15 m), carried out closed-loop on the base, so a component written for the
discrete backend keeps working; ``listen`` is not an action here (the microphone
streams).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time

import zenoh

from interfaces.action import SkillFailure
from interfaces.backend import BackendError
from interfaces.base_driver import BaseDriverClient, BaseUnavailable, Odometry
from interfaces.keys import Keys
from interfaces.messages import (
    BackendInfo,
    ErrorCode,
    ImageHeader,
    Pose,
    SemanticFrame,
    StepReply,
    decode,
)
from interfaces.session import (
    JSON,
    DropCounter,
    attachment_bytes,
    declare_queryable,
    payload_bytes,
    undeclare,
)
from skills.path_follower import FollowerSettings, PathFollower

# A robot has no step budget; the research's step counter is kept for reporting only.
NO_BUDGET = 1_000_000_000


class _NoCancel:
    """The goal context of a step(): nothing to cancel."""

    def check(self) -> None:
        return None


class RobotBackend:
    continuous = True

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        home: BackendInfo,
        base: BaseDriverClient,
        follower: FollowerSettings | None = None,
        frame_max_age_s: float = 2.0,
    ) -> None:
        self.base = base
        self.follower = PathFollower(base, follower)
        self.frame_max_age_s = frame_max_age_s
        self._home = home
        self._info: BackendInfo | None = None
        self.dropped = DropCounter()
        self._lock = threading.Lock()
        self._frame: tuple[bytes, ImageHeader, float] | None = None
        self.steps = 0
        self._sub = session.declare_subscriber(
            keys.camera, zenoh.handlers.Callback(self._on_frame, indirect=False)
        )
        # The robot's pose for everyone on ``state/pose`` (the tree, monitors), as the
        # simulator publishes it: the odometry, at most 10 Hz.
        self._pose_pub = session.declare_publisher(keys.pose, encoding=JSON)
        self._pose_at = 0.0
        base.listeners.append(self._on_odom)
        # The home's map and the body on ``backend/info``, as the simulator serves them:
        # the tree picks its confirming standpoints on it, a monitor draws the plan.
        self._info_q = declare_queryable(session, keys.backend_info, self._on_info)

    def _on_odom(self, odom: Odometry) -> None:
        now = time.monotonic()
        if now - self._pose_at < 0.1:
            return
        self._pose_at = now
        with contextlib.suppress(zenoh.ZError):  # closing
            pose = Pose(x=odom.x, y=odom.y, yaw=odom.yaw, t=odom.t, step=self.steps)
            self._pose_pub.put(pose.encode())

    def _on_frame(self, sample: zenoh.Sample) -> None:
        att = attachment_bytes(sample)
        try:
            if att is None:
                raise ValueError("image without header")
            header = decode(ImageHeader, att)
        except ValueError as exc:  # SchemaError is a ValueError
            self.dropped.add(str(exc))
            return
        with self._lock:
            self._frame = (payload_bytes(sample), header, time.monotonic())

    def info(self) -> BackendInfo:
        if self._info is None:
            try:
                radius = self.base.info().robot_radius
            except BaseUnavailable as exc:
                raise BackendError(str(exc)) from exc
            self._info = self._home.model_copy(
                update={
                    "kind": "robot",
                    "robot_radius": max(radius, self._home.robot_radius),
                    "step_budget": NO_BUDGET,
                    "hour": _hour_now(),
                }
            )
        return self._info

    def pose(self) -> Pose:
        try:
            odom = self.base.odom()
        except BaseUnavailable as exc:
            raise BackendError(str(exc)) from exc
        return Pose(x=odom.x, y=odom.y, yaw=odom.yaw, t=odom.t, step=self.steps)

    def capture(self) -> tuple[bytes, ImageHeader]:
        with self._lock:
            frame = self._frame
        if frame is None:
            raise BackendError("no camera frame yet on sensor/camera")
        age = time.monotonic() - frame[2]
        if age > self.frame_max_age_s:
            raise BackendError(f"the newest camera frame is {age:.1f} s old: camera stalled?")
        return frame[0], frame[1]

    def semantic_frame(self) -> SemanticFrame:
        """No object detector ships for a real camera: the explore skill says so and fails."""
        raise BackendError(
            "this robot has no object detector for exploring: describe the home as a scene "
            "file and run `home-emergency explore --scene FILE` (docs/robot-driver.md)"
        )

    def step(self, action: str) -> StepReply:
        info = self.info()
        ctx = _NoCancel()
        collided = False
        error: ErrorCode | None = None
        try:
            if action in ("turn_left", "turn_right"):
                sign = 1.0 if action == "turn_left" else -1.0
                self.follower.turn(sign * math.radians(info.turn_deg), ctx)
            elif action == "forward":
                o = self.base.odom()
                end = (
                    o.x + info.forward_m * math.cos(o.yaw),
                    o.y + info.forward_m * math.sin(o.yaw),
                )
                self.follower.follow([(o.x, o.y), end], ctx)
            else:
                error = ErrorCode.BAD_ACTION
        except SkillFailure as exc:
            collided = exc.code == ErrorCode.COLLISION
            error = None if collided else ErrorCode.BACKEND_ERROR
        except BaseUnavailable:
            error = ErrorCode.BACKEND_ERROR
        if error is None:
            self.steps += 1
        return StepReply(
            pose=self.pose(),
            collided=collided,
            steps_used=self.steps,
            budget=NO_BUDGET,
            error=error,
        )

    def close(self) -> None:
        if self._on_odom in self.base.listeners:
            self.base.listeners.remove(self._on_odom)
        undeclare(self._sub, self._pose_pub, self._info_q)

    def _on_info(self, query: zenoh.Query) -> None:
        try:
            info = self.info()
        except BackendError as exc:
            raise RuntimeError(f"no backend info yet: {exc}") from exc  # an error reply
        query.reply(query.key_expr, info.encode(), encoding=JSON)


def _hour_now() -> float:
    t = time.localtime()
    return t.tm_hour + t.tm_min / 60.0

"""Following a planned path with a continuous base: pure pursuit over the base driver contract.

Pure pursuit (Coulter, 1992) steers towards a point ``lookahead_m`` ahead on the
path: the arc through it has curvature ``2·sin(α)/L`` (α the bearing of that
point from the heading), so the turn rate is ``v·κ``. It is the controller of
Nav2's Regulated Pure Pursuit, chosen for the same reasons: it needs only the
pose, it cuts no corners that the look-ahead does not cut, and it has one knob.
As in Regulated Pure Pursuit, the robot turns in place when the path is far off
its heading and slows down near the goal and in sharp turns.

Commands go out at ``rate_hz``, well inside the driver's deadman; every exit
path (arrival, failure, cancel) sends a stop.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from pydantic import Field

from interfaces.action import SkillFailure
from interfaces.angles import wrap
from interfaces.base_driver import BaseDriverClient, BaseUnavailable, Odometry
from interfaces.messages import ErrorCode
from interfaces.validation import Document, StrictFloat
from world_model.maps import GridMap

Point = tuple[float, float]


class Cancellable(Protocol):
    """What a goal context offers the follower: raise if the goal was cancelled."""

    def check(self) -> None: ...


class FollowerSettings(Document):
    """Pure pursuit along the planned path (config section ``follower``)."""

    lookahead_m: StrictFloat = Field(default=0.45, gt=0, le=5, json_schema_extra={"unit": "m"})
    """Steer towards the path point this far ahead."""
    max_linear: StrictFloat = Field(default=0.4, gt=0, le=5, json_schema_extra={"unit": "m/s"})
    """Forward speed limit (the base's own limit also applies)."""
    max_angular: StrictFloat = Field(default=1.5, gt=0, le=10, json_schema_extra={"unit": "rad/s"})
    """Turn rate limit (the base's own limit also applies)."""
    turn_in_place_rad: StrictFloat = Field(default=0.9, gt=0, le=3.2)
    """The path this far off the heading: turn on the spot first."""
    goal_tolerance_m: StrictFloat = Field(default=0.15, gt=0, le=2, json_schema_extra={"unit": "m"})
    """Arrived within this distance of the path's end."""
    yaw_tolerance_rad: StrictFloat = Field(default=0.035, gt=0, le=1)
    """A turn is done within this angle (0.035 rad = 2°)."""
    slow_radius_m: StrictFloat = Field(default=0.6, gt=0, le=10, json_schema_extra={"unit": "m"})
    """Slow down within this distance of the goal."""
    rate_hz: StrictFloat = Field(default=20.0, gt=0, le=200, json_schema_extra={"unit": "Hz"})
    """Commands per second (well inside the driver's deadman)."""
    odom_timeout_s: StrictFloat = Field(default=1.0, gt=0, le=60, json_schema_extra={"unit": "s"})
    """No odometry this long: the base is gone."""
    stall_s: StrictFloat = Field(default=6.0, gt=0, le=600, json_schema_extra={"unit": "s"})
    """No progress this long: blocked."""


def _nearest_on_path(p: Point, path: Sequence[Point]) -> tuple[int, float]:
    """(segment index, fraction along it) of the path point nearest to ``p``."""
    best = (0, 0.0, math.inf)
    for i in range(len(path) - 1):
        (ax, ay), (bx, by) = path[i], path[i + 1]
        dx, dy = bx - ax, by - ay
        n = dx * dx + dy * dy
        u = 0.0 if n == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / n))
        d = math.dist(p, (ax + u * dx, ay + u * dy))
        if d < best[2]:
            best = (i, u, d)
    return best[0], best[1]


def lookahead_point(p: Point, path: Sequence[Point], distance: float) -> Point:
    """The point ``distance`` further along the path from the path point nearest to ``p``."""
    if len(path) == 1:
        return path[0]
    i, u = _nearest_on_path(p, path)
    ax, ay = path[i]
    bx, by = path[i + 1]
    cur = (ax + u * (bx - ax), ay + u * (by - ay))
    left = distance
    for j in range(i, len(path) - 1):
        end = path[j + 1]
        seg = math.dist(cur, end)
        if seg >= left:
            f = left / seg if seg > 0 else 0.0
            return (cur[0] + f * (end[0] - cur[0]), cur[1] + f * (end[1] - cur[1]))
        left -= seg
        cur = end
    return path[-1]


def pure_pursuit(
    pose: tuple[float, float, float], path: Sequence[Point], s: FollowerSettings
) -> tuple[float, float]:
    """(linear, angular) speeds that steer ``pose`` along ``path`` towards its end."""
    x, y, yaw = pose
    goal = path[-1]
    to_goal = math.dist((x, y), goal)
    target = lookahead_point((x, y), path, s.lookahead_m)
    alpha = wrap(math.atan2(target[1] - y, target[0] - x) - yaw)
    if abs(alpha) > s.turn_in_place_rad:
        return 0.0, math.copysign(s.max_angular, alpha)
    dist = max(1e-6, math.dist((x, y), target))
    curvature = 2.0 * math.sin(alpha) / dist
    v = s.max_linear * min(1.0, to_goal / s.slow_radius_m + 0.2)
    # Regulated: slow in sharp turns so the turn rate stays within its limit.
    if abs(curvature) * v > s.max_angular:
        v = s.max_angular / abs(curvature)
    return v, max(-s.max_angular, min(s.max_angular, v * curvature))


@dataclass
class FollowResult:
    arrived: bool
    distance: float  # metres driven
    odom: Odometry


class PathFollower:
    """Drives a base along a path (pure pursuit) or turns it on the spot, on odometry."""

    def __init__(self, base: BaseDriverClient, settings: FollowerSettings | None = None) -> None:
        self.base = base
        self.settings = settings or FollowerSettings()

    def _limits(self) -> FollowerSettings:
        s = self.settings
        info = self.base.info()
        return s.model_copy(
            update={
                "max_linear": min(s.max_linear, info.max_linear),
                "max_angular": min(s.max_angular, info.max_angular),
            }
        )

    def _odom(self) -> Odometry:
        try:
            return self.base.odom(self.settings.odom_timeout_s)
        except BaseUnavailable as exc:
            raise SkillFailure(ErrorCode.BACKEND_ERROR, str(exc)) from exc

    def _check_safety(self, odom: Odometry) -> None:
        safety = self.base.safety()
        if safety is not None and (safety.bumper or safety.cliff):
            what = "bumper pressed" if safety.bumper else "cliff detected"
            raise SkillFailure(
                ErrorCode.COLLISION if safety.bumper else ErrorCode.BLOCKED,
                f"{what}{': ' + safety.message if safety.message else ''}",
            )

    def follow(
        self,
        path: Sequence[Point],
        ctx: Cancellable,
        max_distance: float = math.inf,
        grid: GridMap | None = None,
        radius: float = 0.0,
    ) -> FollowResult:
        """Drive along ``path`` until its end, ``max_distance`` driven, or a failure.

        With ``grid``, the stretch just ahead is checked on the map at every cycle:
        a path that runs into an obstacle (the map changed, the robot drifted)
        fails with ``BLOCKED`` so the caller replans.
        """
        s = self._limits()
        period = 1.0 / s.rate_hz
        odom = self._odom()
        driven, last = 0.0, (odom.x, odom.y)
        best_left, best_at = math.inf, time.monotonic()
        try:
            while True:
                ctx.check()
                self._check_safety(odom)
                here = (odom.x, odom.y)
                left = math.dist(here, path[-1])
                if left <= s.goal_tolerance_m:
                    return FollowResult(True, driven, odom)
                if driven >= max_distance:
                    return FollowResult(False, driven, odom)
                if left < best_left - 0.05:
                    best_left, best_at = left, time.monotonic()
                elif time.monotonic() - best_at > s.stall_s:
                    raise SkillFailure(
                        ErrorCode.BLOCKED,
                        f"no progress for {s.stall_s:.0f} s, {left:.2f} m from the goal",
                    )
                v, w = pure_pursuit((odom.x, odom.y, odom.yaw), path, s)
                if grid is not None and v > 0:
                    ahead = (
                        odom.x + 0.15 * math.cos(odom.yaw),
                        odom.y + 0.15 * math.sin(odom.yaw),
                    )
                    if not grid.segment_clear(here, ahead, radius):
                        raise SkillFailure(
                            ErrorCode.BLOCKED,
                            "the way ahead is not clear on the map",
                        )
                self.base.send(v, w)
                nxt = self.base.wait_newer(odom.seq, period * 4)
                # No fresh odometry: _odom() raises once it has stopped for good.
                odom = self._odom() if nxt is None else nxt
                driven += math.dist(last, (odom.x, odom.y))
                last = (odom.x, odom.y)
        finally:
            self.base.stop()

    def turn(self, radians: float, ctx: Cancellable) -> Odometry:
        """Turn on the spot by ``radians`` (positive: counter-clockwise)."""
        s = self._limits()
        odom = self._odom()
        turned, last_yaw = 0.0, odom.yaw
        started = time.monotonic()
        budget = abs(radians) / max(0.05, s.max_angular) * 3.0 + 3.0
        try:
            while True:
                ctx.check()
                self._check_safety(odom)
                left = radians - turned
                if abs(left) <= s.yaw_tolerance_rad:
                    return odom
                if time.monotonic() - started > budget:
                    raise SkillFailure(
                        ErrorCode.BLOCKED,
                        f"turned {math.degrees(turned):.0f}° of {math.degrees(radians):.0f}° "
                        f"in {budget:.0f} s",
                    )
                # Proportional near the end, saturated otherwise; a floor beats static friction.
                w = max(0.15, min(s.max_angular, 2.5 * abs(left)))
                self.base.send(0.0, math.copysign(w, left))
                nxt = self.base.wait_newer(odom.seq, 4.0 / s.rate_hz)
                odom = nxt if nxt is not None else self._odom()
                turned += wrap(odom.yaw - last_yaw)
                last_yaw = odom.yaw
        finally:
            self.base.stop()

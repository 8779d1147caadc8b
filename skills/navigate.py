"""The navigate skill: plan with OMPL, then follow the path with discrete actions.

A goal drives at most ``max_steps`` actions (a *leg*) and reports how far it
got, so the tree can look around between legs (verification while moving) and
decide again. The follower never drives into an obstacle: before every forward
step it checks the move on the map and replans if the move is not clear.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

from interfaces.action import GoalContext, SkillFailure, refused
from interfaces.angles import wrap
from interfaces.backend import Backend, BackendError
from interfaces.messages import ErrorCode, NavigateFeedback, NavigateGoal, NavigateResult, Pose
from skills.path_follower import PathFollower
from skills.planning import OmplPlanner, Plan, PlanningError
from world_model.maps import grid_from_info


def _to_segment(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    n = ax * ax + ay * ay
    u = 0.0 if n == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / n))
    return math.dist(p, (a[0] + u * ax, a[1] + u * ay))


@dataclass
class _Cache:
    planner: OmplPlanner
    episode: str
    # The last path followed: the next leg towards the same target picks it up.
    target: tuple[float, float] | None = None
    waypoints: list[tuple[float, float]] | None = None
    # Made on the first drive the margin rules out (see NavigateSkill._squeeze).
    bare: OmplPlanner | None = None


class NavigateSkill:
    def __init__(
        self,
        backend: Backend,
        planner_name: str = "RRTConnect",
        plan_iterations: int = 20000,
        clearance_margin: float = 0.05,
        tolerance: float = 0.3,
        seed: int = 1,
        follower: PathFollower | None = None,
    ) -> None:
        self.backend = backend
        # A continuous base: follow the path with pure pursuit instead of discrete steps.
        self.follower = follower
        self.planner_name = planner_name
        self.plan_iterations = plan_iterations
        self.margin = clearance_margin
        self.tolerance = tolerance
        self.seed = seed
        self._cache: _Cache | None = None
        self.plans = 0

    def _planner(self) -> OmplPlanner:
        info = self.backend.info()
        if self._cache is None or self._cache.episode != info.episode_id:
            grid = grid_from_info(info)
            planner = OmplPlanner(
                grid, info.robot_radius + self.margin, self.planner_name, self.plan_iterations
            )
            self._cache = _Cache(planner, info.episode_id)
        return self._cache.planner

    def execute(self, goal: NavigateGoal, ctx: GoalContext) -> NavigateResult:
        try:
            return self._drive(goal, ctx)
        except Exception:
            # A failed drive's path is not picked up again: the recovery plans afresh.
            if self._cache is not None:
                self._cache.waypoints = None
            raise

    def _drive(self, goal: NavigateGoal, ctx: GoalContext) -> NavigateResult:
        info = self.backend.info()
        planner = self._planner()
        target = goal.target
        max_steps = goal.max_steps
        tolerance = goal.tolerance or self.tolerance
        pose = self.backend.pose()
        turn = math.radians(info.turn_deg)
        steps = 0
        replans = 0
        waypoints = self._resume(planner, pose, target) or self._plan(
            planner, pose, target, replans
        )
        if self.follower is not None:
            return self._follow(
                planner, info.forward_m, pose, target, waypoints, max_steps, ctx, tolerance
            )
        k = 1
        while True:
            ctx.check()
            if math.dist((pose.x, pose.y), target) <= tolerance or k >= len(waypoints):
                return NavigateResult(arrived=True, steps=steps, pose=pose, replans=replans)
            if steps >= max_steps:
                return NavigateResult(arrived=False, steps=steps, pose=pose, replans=replans)
            # Look ahead to the farthest waypoint in a clear straight line.
            while k + 1 < len(waypoints) and planner.grid.segment_clear(
                (pose.x, pose.y), waypoints[k + 1], planner.radius
            ):
                k += 1
            wx, wy = waypoints[k]
            if math.dist((pose.x, pose.y), (wx, wy)) < info.forward_m * 0.6:
                k += 1
                continue
            err = wrap(math.atan2(wy - pose.y, wx - pose.x) - pose.yaw)
            if abs(err) > turn / 2:
                action = "turn_left" if err > 0 else "turn_right"
            else:
                nx = pose.x + info.forward_m * math.cos(pose.yaw)
                ny = pose.y + info.forward_m * math.sin(pose.yaw)
                if not planner.grid.segment_clear((pose.x, pose.y), (nx, ny), info.robot_radius):
                    replans += 1
                    if replans > 5:
                        raise SkillFailure(
                            ErrorCode.BLOCKED,
                            f"cannot make progress towards {target}",
                            NavigateResult(arrived=False, steps=steps, pose=pose, replans=replans),
                        )
                    waypoints = self._plan(planner, pose, target, replans)
                    k = 1
                    continue
                action = "forward"
            reply = self.backend.step(action)
            if reply.error:
                raise refused(
                    reply,
                    action,
                    NavigateResult(arrived=False, steps=steps, pose=pose, replans=replans),
                )
            steps += 1
            pose = reply.pose
            if reply.collided:
                raise SkillFailure(
                    ErrorCode.COLLISION,
                    f"collided moving towards {target}",
                    NavigateResult(arrived=False, steps=steps, pose=pose, replans=replans),
                )
            if steps % 4 == 0:
                ctx.feedback(NavigateFeedback(steps=steps, x=pose.x, y=pose.y, yaw=pose.yaw))

    def _follow(
        self,
        planner: OmplPlanner,
        forward_m: float,
        pose: Pose,
        target: tuple[float, float],
        waypoints: list[tuple[float, float]],
        max_steps: int,
        ctx: GoalContext,
        tolerance: float,
    ) -> NavigateResult:
        """Drive the path with the continuous base; a leg is ``max_steps`` forward steps long.

        Steps are reported as distance over the research's forward step, so the
        tree's legs mean the same on either backend.
        """
        assert self.follower is not None
        replans = 0
        driven = 0.0
        budget = max_steps * forward_m
        while True:
            try:
                res = self.follower.follow(
                    waypoints, ctx, budget - driven, planner.grid, self.backend.info().robot_radius
                )
            except SkillFailure as exc:
                if exc.code != ErrorCode.BLOCKED or replans >= 5:
                    if exc.partial is None:
                        with contextlib.suppress(BackendError):  # else the last pose known
                            pose = self.backend.pose()
                        exc.partial = NavigateResult(
                            arrived=False,
                            steps=int(round(driven / forward_m)),
                            pose=pose,
                            replans=replans,
                        )
                    raise
                replans += 1
                pose = self.backend.pose()
                waypoints = self._plan(planner, pose, target, replans)
                continue
            driven += res.distance
            pose = self.backend.pose()
            arrived = res.arrived or math.dist((pose.x, pose.y), target) <= tolerance
            return NavigateResult(
                arrived=arrived,
                steps=max(1, int(round(driven / forward_m))),
                pose=pose,
                replans=replans,
            )

    def _resume(
        self, planner: OmplPlanner, pose: Pose, target: tuple[float, float]
    ) -> list[tuple[float, float]] | None:
        """The rest of the last path when this goal continues it (legs of one drive).

        Between legs the robot only turns in place, so the path from the end of
        the segment it is on is still valid; a new target, or a robot that cannot
        see that point, plans afresh.
        """
        cache = self._cache
        if cache is None or cache.target != target or not cache.waypoints:
            return None
        here = (pose.x, pose.y)
        path = cache.waypoints
        if len(path) < 2:
            return None
        # The segment the robot is on (nearest to it); it drives on to that segment's end.
        i = min(range(len(path) - 1), key=lambda j: _to_segment(here, path[j], path[j + 1]))
        nxt = path[i + 1]
        if not planner.grid.segment_clear(here, nxt, planner.radius):
            return None
        return [here, *path[i + 1 :]]

    def _plan(
        self,
        planner: OmplPlanner,
        pose: Pose,
        target: tuple[float, float],
        attempt: int,
    ) -> list[tuple[float, float]]:
        try:
            self.plans += 1
            # The seed depends on where the robot is, so a replan from the same place
            # is the same plan and a replan from elsewhere is a fresh one.
            seed = (
                self.seed + attempt * 7919 + int(abs(pose.x) * 1000) * 31 + int(abs(pose.y) * 1000)
            )
            # A new drive picks the shortest of a few routes; it is then followed leg
            # after leg (see _resume), so its quality matters more than one plan's cost.
            plan = planner.plan((pose.x, pose.y), target, seed=seed, tries=3 if attempt == 0 else 1)
        except PlanningError as exc:
            squeezed = self._squeeze(planner, pose, target, seed)
            if squeezed is not None:
                return self._keep(target, list(squeezed.waypoints))
            raise SkillFailure(
                ErrorCode.PLAN_FAILED,
                str(exc),
                NavigateResult(arrived=False, steps=0, pose=pose, replans=attempt),
            ) from exc
        return self._keep(target, list(plan.waypoints))

    def _keep(
        self, target: tuple[float, float], waypoints: list[tuple[float, float]]
    ) -> list[tuple[float, float]]:
        if self._cache is not None:
            self._cache.target, self._cache.waypoints = target, waypoints
        return waypoints

    def _squeeze(
        self, planner: OmplPlanner, pose: Pose, target: tuple[float, float], seed: int
    ) -> Plan | None:
        """A plan at the bare robot radius when the clearance margin leaves no way.

        Furniture by a door can leave a gap the robot fits through only without the
        margin (0.5-0.6 m for a 0.5 m robot); refusing it would leave a whole room
        unsearched. The bumper still guards the squeeze.
        """
        radius = self.backend.info().robot_radius
        cache = self._cache
        if cache is None or planner.radius <= radius:
            return None
        if cache.bare is None:
            cache.bare = OmplPlanner(planner.grid, radius, self.planner_name, self.plan_iterations)
        try:
            return cache.bare.plan((pose.x, pose.y), target, seed=seed)
        except PlanningError:
            return None

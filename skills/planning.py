"""Path planning with OMPL on the occupancy map inflated by the robot radius."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from world_model.maps import GridMap

# OMPL logs to stderr from C++; failures surface as PlanningError instead.
ou.setLogLevel(ou.LOG_NONE)

# OMPL draws every planner's seed from one process-wide generator: re-seeding it
# before each plan makes a plan depend only on (map, start, goal, seed), and the
# lock keeps concurrent plans in one process from interleaving their draws.
_OMPL_LOCK = threading.Lock()

_PLANNERS = {
    "RRTConnect": og.RRTConnect,
    "RRTstar": og.RRTstar,
    "PRM": og.PRM,
    "KPIECE1": og.KPIECE1,
}


class _Iterations:
    """A planner termination condition: true after ``limit`` checks (one per iteration)."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.count = 0

    def __call__(self) -> bool:
        self.count += 1
        return self.count > self.limit


class PlanningError(RuntimeError):
    """No path: the start or goal is blocked, or the planner found none in time."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class Plan:
    waypoints: tuple[tuple[float, float], ...]
    length: float
    plan_ms: float
    simplify_ms: float


class OmplPlanner:
    """Plans 2-D paths for a disc robot: OMPL sampling planner + simplification."""

    def __init__(
        self,
        grid: GridMap,
        radius: float,
        planner: str = "RRTConnect",
        plan_iterations: int = 20000,
        simplify: bool = True,
    ) -> None:
        if planner not in _PLANNERS:
            raise ValueError(f"planner: {planner!r} is not one of {', '.join(_PLANNERS)}")
        self.grid = grid
        self.radius = radius
        self.planner_name = planner
        if plan_iterations < 1:
            raise ValueError(f"plan_iterations: expected >= 1, got {plan_iterations}")
        self.plan_iterations = plan_iterations
        self.simplify = simplify
        self._free: NDArray[np.bool_] = grid.free_for(radius)
        rows, cols = grid.shape
        self._bounds = (
            grid.origin[0],
            grid.origin[1],
            grid.origin[0] + cols * grid.resolution,
            grid.origin[1] + rows * grid.resolution,
        )
        self._valid = self._validity_check()

    def _validity_check(self) -> Callable[[float, float], bool]:
        """The state check OMPL calls thousands of times a plan: a closure over plain
        values, without attribute lookups or numpy scalar indexing."""
        x0, y0 = self._bounds[0], self._bounds[1]
        res = self.grid.resolution
        rows, cols = self._free.shape
        free = self._free.astype(np.uint8).tobytes()
        floor = math.floor

        def valid(x: float, y: float) -> bool:
            col = floor((x - x0) / res)
            row = floor((y - y0) / res)
            # A plain bool: OMPL's bindings raise std::bad_cast on numpy.bool_.
            return 0 <= row < rows and 0 <= col < cols and free[row * cols + col] == 1

        return valid

    def valid(self, x: float, y: float) -> bool:
        return self._valid(x, y)

    def snap(self, x: float, y: float) -> tuple[float, float] | None:
        """The nearest point where the robot fits (None if the map has none)."""
        if self.valid(x, y):
            return (x, y)
        cell = self.grid.nearest_free(x, y, self.radius)
        return None if cell is None else self.grid.to_world(cell)

    def plan(
        self, start: tuple[float, float], goal: tuple[float, float], seed: int = 1, tries: int = 1
    ) -> Plan:
        """A collision-free path; with ``tries`` > 1 the shortest of that many seeded runs.

        RRTConnect returns whichever route it finds first, and simplification
        cannot move a path to another doorway: a few runs pick the short route.
        """
        if not self.valid(*start):
            snapped = self.snap(*start)
            if snapped is None or math.dist(snapped, start) > 0.5:
                raise PlanningError(
                    "PLAN_FAILED", f"start {start} is not free for radius {self.radius}"
                )
            start = snapped
        snapped_goal = self.snap(*goal)
        if snapped_goal is None:
            raise PlanningError("PLAN_FAILED", f"goal {goal} has no free space near it")
        goal = snapped_goal
        if math.dist(start, goal) < 1e-6:
            return Plan((start,), 0.0, 0.0, 0.0)
        if self.grid.segment_clear(start, goal, self.radius):
            return Plan((start, goal), math.dist(start, goal), 0.0, 0.0)
        best: Plan | None = None
        for k in range(max(1, tries)):
            with _OMPL_LOCK:
                ou.RNG.setSeed(max(1, int(seed) + k))
                plan = self._plan_locked(start, goal)
            if best is None or plan.length < best.length:
                best = plan
        assert best is not None
        return best

    def _plan_locked(self, start: tuple[float, float], goal: tuple[float, float]) -> Plan:
        import time

        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        x0, y0, x1, y1 = self._bounds
        bounds.setLow(0, x0)
        bounds.setLow(1, y0)
        bounds.setHigh(0, x1)
        bounds.setHigh(1, y1)
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        valid = self._valid
        ss.setStateValidityChecker(lambda s: valid(s[0], s[1]))
        si = ss.getSpaceInformation()
        # OMPL checks motions every 1 % of the extent by default (~0.2 m): that clips
        # wall corners, so check at the cell size instead.
        si.setStateValidityCheckingResolution(self.grid.resolution / max(x1 - x0, y1 - y0))
        ss.setPlanner(_PLANNERS[self.planner_name](si))
        s, g = space.allocState(), space.allocState()
        s[0], s[1] = start
        g[0], g[1] = goal
        ss.setStartAndGoalStates(s, g)
        t0 = time.perf_counter()
        # Bounded by iterations, not seconds: under any load the same plan comes out.
        budget = _Iterations(self.plan_iterations)
        ptc = ob.PlannerTerminationCondition(budget)
        solved = ss.solve(ptc)
        del ptc
        t1 = time.perf_counter()
        if not solved or not ss.haveExactSolutionPath():
            raise PlanningError(
                "PLAN_FAILED",
                f"no path from {start} to {goal} in {self.plan_iterations} iterations",
            )
        if self.simplify:
            ss.simplifySolution()
        t2 = time.perf_counter()
        path = ss.getSolutionPath()
        pts = tuple(
            (float(path.getState(i)[0]), float(path.getState(i)[1]))
            for i in range(path.getStateCount())
        )
        return Plan(pts, float(path.length()), (t1 - t0) * 1e3, (t2 - t1) * 1e3)

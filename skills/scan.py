"""The scan skill: turn on the spot in 15° steps (a 360° look is 24 of them).

The tree scans a room in slices (e.g. 45°) and verifies the view after each,
so a goal turns ``degrees`` and stops; the direction alternates nothing — the
tree decides.
"""

from __future__ import annotations

import math

from interfaces.action import GoalContext, refused
from interfaces.backend import Backend
from interfaces.messages import ScanGoal, ScanResult
from skills.path_follower import PathFollower


class ScanSkill:
    def __init__(self, backend: Backend, follower: PathFollower | None = None) -> None:
        self.backend = backend
        # A continuous base turns the whole angle in one closed-loop motion.
        self.follower = follower

    def execute(self, goal: ScanGoal, ctx: GoalContext) -> ScanResult:
        info = self.backend.info()
        action = "turn_left" if goal.direction == "left" else "turn_right"
        turns = max(1, math.ceil(goal.degrees / info.turn_deg - 1e-9))
        if self.follower is not None:
            sign = 1.0 if action == "turn_left" else -1.0
            self.follower.turn(sign * math.radians(goal.degrees), ctx)
            return ScanResult(turns=turns, pose=self.backend.pose())
        pose = None
        for i in range(turns):
            ctx.check()
            reply = self.backend.step(action)
            if reply.error:
                raise refused(reply, action, ScanResult(turns=i, pose=pose))
            pose = reply.pose
        return ScanResult(turns=turns, pose=pose)

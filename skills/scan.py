"""The scan skill: turn on the spot in 15° steps (a 360° look is 24 of them).

The tree scans a room in slices (e.g. 45°) and verifies the view after each,
so a goal turns ``degrees`` and stops; the direction alternates nothing — the
tree decides.
"""

from __future__ import annotations

import math
from typing import Any

from interfaces.action import GoalContext, SkillFailure
from interfaces.backend import Backend
from interfaces.messages import ErrorCode, SkillGoal
from skills.path_follower import PathFollower


def validate_scan(goal: SkillGoal) -> str | None:
    deg = goal.params.get("degrees", 360)
    if not isinstance(deg, int | float) or not 0 < deg <= 720:
        return "params.degrees: expected a number in (0, 720]"
    if goal.params.get("direction", "left") not in ("left", "right"):
        return "params.direction: expected 'left' or 'right'"
    return None


class ScanSkill:
    def __init__(self, backend: Backend, follower: PathFollower | None = None) -> None:
        self.backend = backend
        # A continuous base turns the whole angle in one closed-loop motion.
        self.follower = follower

    def execute(self, goal: SkillGoal, ctx: GoalContext) -> dict[str, Any]:
        info = self.backend.info()
        degrees = float(goal.params.get("degrees", 360))
        action = "turn_left" if goal.params.get("direction", "left") == "left" else "turn_right"
        turns = max(1, math.ceil(degrees / info.turn_deg - 1e-9))
        if self.follower is not None:
            sign = 1.0 if action == "turn_left" else -1.0
            self.follower.turn(sign * math.radians(degrees), ctx)
            return {"turns": turns, "pose": self.backend.pose().to_dict()}
        pose = None
        for i in range(turns):
            ctx.check()
            reply = self.backend.step(action)
            if reply.error:
                code = (
                    ErrorCode.BUDGET_EXHAUSTED
                    if reply.error == "BUDGET_EXHAUSTED"
                    else ErrorCode.BACKEND_ERROR
                )
                raise SkillFailure(code, f"backend refused {action}: {reply.error}", {"turns": i})
            pose = reply.pose
        assert pose is not None
        return {"turns": turns, "pose": pose.to_dict()}

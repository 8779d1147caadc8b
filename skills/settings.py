"""Settings of the skills: the ``navigation``, ``verify`` and ``alert`` config sections."""

from __future__ import annotations

import typing
from dataclasses import dataclass

PlannerName = typing.Literal["RRTConnect", "RRTstar", "PRM", "KPIECE1"]


@dataclass(frozen=True)
class NavigationSettings:
    planner: PlannerName = "RRTConnect"
    plan_time_s: float = 0.5
    # Plan on the map inflated by the robot radius plus this margin.
    clearance_margin: float = 0.05
    simplify: bool = True
    # Followed within this many metres of a waypoint before turning to the next.
    waypoint_tolerance: float = 0.12
    seed: int = 1

    def __post_init__(self) -> None:
        if self.plan_time_s <= 0:
            raise ValueError(f"plan_time_s: expected > 0, got {self.plan_time_s}")


@dataclass(frozen=True)
class VerifySettings:
    backend: typing.Literal["sim", "vlm"] = "sim"
    timeout_s: float = 20.0


@dataclass(frozen=True)
class AlertSettings:
    resend_s: float = 5.0
    include_image: bool = True

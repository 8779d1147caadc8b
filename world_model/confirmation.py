"""The confirmation policy every agent uses before it raises an alert.

A first "yes" from the verifier is a *candidate*. The policy says how to get the
next look (step towards what was seen while it is far, else turn a little) and
how many agreeing looks make it a confirmed emergency. The tree and the
benchmark's baselines share one :class:`ConfirmationPolicy`, so they pay the
same steps for the same confirmation and their false-alarm rates compare.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from world_model.maps import GridMap

# How far along the heading the place of what was seen is taken: a look's reach.
LOOK_REACH_M = 2.5


@dataclass(frozen=True)
class ConfirmationPolicy:
    views: int = 4  # agreeing views, the first included; 1 = report the first "yes"
    approach_when_beyond_m: float = 1.5  # step closer while farther than this from it
    approach_step_m: float = 0.6  # at most this much closer per confirming move ...
    stop_short_m: float = 1.0  # ... stopping this short of what was seen
    turn_deg: float = 15.0  # otherwise a turn on the spot gives the next view

    def __post_init__(self) -> None:
        if self.views < 1:
            raise ValueError(f"views: expected >= 1, got {self.views}")
        for name in ("approach_when_beyond_m", "approach_step_m", "stop_short_m", "turn_deg"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected >= 0, got {getattr(self, name)}")

    def should_approach(self, robot: tuple[float, float], seen: tuple[float, float]) -> bool:
        """Whether the next confirming move steps towards what was seen (else it turns)."""
        return math.dist(robot, seen) > self.approach_when_beyond_m

    def approach_distance(self, robot: tuple[float, float], seen: tuple[float, float]) -> float:
        """How far to drive straight ahead towards what was seen (m)."""
        return max(0.0, min(self.approach_step_m, math.dist(robot, seen) - self.stop_short_m))

    def agrees(self, candidate_class: str | None, view_class: str | None) -> bool:
        """Only views that saw the same kind of emergency confirm each other."""
        return candidate_class == view_class

    def confirmed(self, agreeing_views: int) -> bool:
        return agreeing_views >= self.views


FIRST_YES = ConfirmationPolicy(views=1)


def looking_at(
    grid: GridMap, x: float, y: float, yaw: float, reach_m: float = LOOK_REACH_M
) -> tuple[str | None, tuple[float, float]]:
    """The room and point the camera looks at: along the heading to a wall or ``reach_m``.

    A verifier says *that* something is wrong, not where; an alert names the room
    in front of the robot, which may differ from the room it is in (it saw the
    person through a door).
    """
    step = grid.resolution
    last = (x, y)
    d = step
    while d <= reach_m:
        px, py = x + d * math.cos(yaw), y + d * math.sin(yaw)
        cell = grid.to_cell(px, py)
        if not grid.in_bounds(cell) or grid.room_index[cell] < 0:
            break
        if grid.occupied[cell] and grid.room_at(px, py) != grid.room_at(*last):
            break  # a wall between rooms
        last = (px, py)
        d += step
    return grid.room_at(*last), last

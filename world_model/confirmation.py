"""The confirmation policy every agent uses before it raises an alert.

A first "yes" from the verifier is a *candidate*. The policy says how to get the
next look and when the looks so far make a confirmed emergency. The tree and the
benchmark's baselines share one :class:`ConfirmationPolicy`, so they pay the
same steps for the same confirmation and their false-alarm rates compare.

Two modes (``tree.confirm_mode``):

- ``count``: ``views`` agreeing views in a row; the next look comes after
  stepping straight ahead while far, else a turn on the spot; a "no" drops it.
- ``sequential``: a sequential probability ratio test over the verifier's
  answers (:class:`Evidence`, :meth:`ConfirmationPolicy.decide`): accept, reject
  or look again, the next look from the standpoint that gives the most
  information for its steps (:meth:`ConfirmationPolicy.next_view`): nearer the
  detection by more than a decoy's "same view" range, or from a clearly
  different side, always facing it.

The sequential test weighs H1 (a real emergency at the detection) against H0
(a decoy there, or a one-off false "yes"), with the error rates of the shared
harness's verifier as its parameters (:class:`VerifierRates`, equal to the
simulator's ``VerifierModel``; a test keeps them equal):

- a real emergency in a good view (within ``good_distance``) is missed with
  ``p_miss_base`` (0.04), rising ``p_miss_per_m`` (0.10) per metre beyond it;
- a decoy says "yes" with ``p_decoy`` (0.03) the first time; a view within
  ``same_side_rad`` (45°) of bearing and ``same_range_m`` (1 m) of distance of
  one already judged repeats its verdict (no new evidence), a clearly different
  side or a much closer view is a fresh draw, "yes" with ``p_decoy_fresh`` (0.02).

So a first "yes" multiplies the odds of H1 by (1 - miss) / 0.03 (32 at a good
view), a "yes" from a fresh viewpoint by (1 - miss) / 0.02 (48), a "yes" from a
side already seen by (1 - miss) (about nothing: a decoy would repeat itself), a
"no" with the detection in view by miss / 0.98 (about 1/25). The test accepts at
posterior odds >= (1 - beta) / alpha and rejects at <= beta / (1 - alpha) (Wald),
with alpha = 0.001 (false confirmation per candidate) and beta = 0.1 and prior
odds 1: a real emergency is confirmed by two agreeing views from independent
viewpoints, one miss does not lose it, and a decoy needs two independent false
"yes" answers (0.03 x 0.02) to be confirmed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from interfaces.angles import wrap
from world_model.maps import GridMap

# How far along the heading the place of what was seen is taken: a look's reach.
LOOK_REACH_M = 2.5
CONFIRMATION_MODES = ("count", "sequential")
ACCEPT, REJECT, LOOK_AGAIN = "accept", "reject", "look_again"
# Detections of the same class this close are the same thing (the verifier's location).
SAME_PLACE_M = 1.0


@dataclass(frozen=True)
class VerifierRates:
    """The shared harness's verifier error rates: the sequential test's parameters."""

    p_miss_base: float = 0.04
    good_distance: float = 3.0
    p_miss_per_m: float = 0.10
    p_decoy: float = 0.03
    p_decoy_fresh: float = 0.02
    same_side_rad: float = math.pi / 4
    same_range_m: float = 1.0
    hfov_deg: float = 90.0
    view_max_distance: float = 5.0

    def p_miss(self, distance: float) -> float:
        """A real emergency's miss rate at this distance, in view and unoccluded."""
        p = self.p_miss_base + self.p_miss_per_m * max(0.0, distance - self.good_distance)
        return min(0.95, p)


@dataclass(frozen=True)
class Evidence:
    """What the looks at one candidate say: its place, the posterior log-odds of a real
    emergency, the viewpoints (bearing from it, distance) that said "yes", and those of
    every look (the next one is taken from none of them)."""

    target: tuple[float, float]
    log_odds: float
    yes_views: tuple[tuple[float, float], ...]
    looks: int = 1
    views: tuple[tuple[float, float], ...] = ()
    # Standpoints a drive could not reach (a tighter planner than the map's free test).
    blocked: tuple[tuple[float, float], ...] = ()

    @property
    def p_real(self) -> float:
        return 1.0 / (1.0 + math.exp(-self.log_odds))


def _viewpoint(robot: tuple[float, float], target: tuple[float, float]) -> tuple[float, float]:
    dx, dy = robot[0] - target[0], robot[1] - target[1]
    return math.atan2(dy, dx), math.hypot(dx, dy)


# A standpoint this near one a drive could not reach is taken as unreachable too.
BLOCKED_NEAR_M = 0.3


@dataclass(frozen=True)
class ConfirmationPolicy:
    mode: str = "sequential"  # "sequential" | "count"
    views: int = 4  # count: agreeing views, the first included; 1 = report the first "yes"
    approach_when_beyond_m: float = 1.5  # count: step closer while farther than this from it
    approach_step_m: float = 0.6  # count: at most this much closer per confirming move ...
    stop_short_m: float = 1.0  # ... stopping this short of what was seen
    turn_deg: float = 15.0  # count: otherwise a turn on the spot gives the next view
    # sequential: Wald's error rates, the prior odds of a first "yes" being real, and
    # the looks (the first included) after which an undecided candidate is dropped.
    alpha: float = 0.001
    beta: float = 0.1
    prior_odds: float = 1.0
    max_looks: int = 6
    closest_m: float = 0.8  # sequential: never stand nearer the detection than this
    # sequential: reach a standpoint to within this: a look from short of it may not
    # be the fresh view it was chosen for (the freshness margins are 0.2 m).
    stand_tolerance_m: float = 0.1
    rates: VerifierRates = field(default_factory=VerifierRates)

    def __post_init__(self) -> None:
        if self.mode not in CONFIRMATION_MODES:
            modes = ", ".join(CONFIRMATION_MODES)
            raise ValueError(f"mode: expected one of {modes}, got {self.mode!r}")
        if self.views < 1:
            raise ValueError(f"views: expected >= 1, got {self.views}")
        if self.max_looks < 1:
            raise ValueError(f"max_looks: expected >= 1, got {self.max_looks}")
        for name in ("approach_when_beyond_m", "approach_step_m", "stop_short_m", "turn_deg"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected >= 0, got {getattr(self, name)}")
        for name in ("alpha", "beta"):
            if not 0.0 < getattr(self, name) < 0.5:
                raise ValueError(f"{name}: expected in (0, 0.5), got {getattr(self, name)}")
        if not self.prior_odds > 0:
            raise ValueError(f"prior_odds: expected > 0, got {self.prior_odds}")

    @property
    def sequential(self) -> bool:
        return self.mode == "sequential"

    # --- count ---------------------------------------------------------------------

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

    # --- sequential ------------------------------------------------------------------

    def same_place(self, target: tuple[float, float], where: tuple[float, float] | None) -> bool:
        """Whether a "yes" located at ``where`` is about the candidate (no location: yes)."""
        return where is None or math.dist(target, where) <= SAME_PLACE_M

    def start(self, robot: tuple[float, float], target: tuple[float, float]) -> Evidence:
        """The evidence after the first "yes", seen from ``robot``."""
        r = self.rates
        bearing, dist = _viewpoint(robot, target)
        llr = math.log(self.prior_odds) + math.log((1.0 - r.p_miss(dist)) / r.p_decoy)
        return Evidence(target, llr, ((bearing, dist),), 1, ((bearing, dist),))

    def in_view(self, ev: Evidence, robot: tuple[float, float], yaw: float) -> bool:
        """Whether the detection is in the camera's field of view from this pose."""
        r = self.rates
        bearing = math.atan2(ev.target[1] - robot[1], ev.target[0] - robot[0])
        near = math.dist(robot, ev.target) <= r.view_max_distance
        return near and abs(wrap(bearing - yaw)) <= math.radians(r.hfov_deg) / 2

    def fresh(
        self,
        ev: Evidence,
        robot: tuple[float, float],
        of: tuple[tuple[float, float], ...] | None = None,
    ) -> bool:
        """Whether a look from here is independent of the views ``of`` (default: every "yes"
        so far) against a decoy: a clearly different side or a much closer (or farther)
        view than each of them."""
        r = self.rates
        bearing, dist = _viewpoint(robot, ev.target)
        return all(
            abs(wrap(bearing - b)) > r.same_side_rad or abs(dist - d) > r.same_range_m
            for b, d in (ev.yes_views if of is None else of)
        )

    def update(self, ev: Evidence, robot: tuple[float, float], yaw: float, yes: bool) -> Evidence:
        """The evidence after one more look from ``(robot, yaw)``: ``yes`` an agreeing
        "yes" (same class, same place), else a "no" (or a "yes" about something else)."""
        r = self.rates
        bearing, dist = _viewpoint(robot, ev.target)
        p_hit = 1.0 - r.p_miss(dist)
        if yes:
            # A decoy repeats its verdict to a view like one it already fooled.
            p_h0 = r.p_decoy_fresh if self.fresh(ev, robot) else 1.0
            llr = math.log(p_hit / p_h0)
            views = (*ev.yes_views, (bearing, dist))
        elif self.in_view(ev, robot, yaw):
            llr = math.log((1.0 - p_hit) / (1.0 - r.p_decoy_fresh))
            views = ev.yes_views
        else:
            llr, views = 0.0, ev.yes_views  # it was not in view: no evidence either way
        return replace(
            ev,
            log_odds=ev.log_odds + llr,
            yes_views=views,
            looks=ev.looks + 1,
            views=(*ev.views, (bearing, dist)),
        )

    def decide(self, ev: Evidence) -> str:
        """Wald's test: accept, reject, or look again (dropped after ``max_looks``)."""
        if ev.log_odds >= math.log((1.0 - self.beta) / self.alpha):
            return ACCEPT
        if ev.log_odds <= math.log(self.beta / (1.0 - self.alpha)) or ev.looks >= self.max_looks:
            return REJECT
        return LOOK_AGAIN

    def next_view(
        self,
        ev: Evidence,
        robot: tuple[float, float, float],
        grid: GridMap,
        radius: float,
        forward_m: float = 0.15,
        turn_step_deg: float = 15.0,
    ) -> tuple[float, float] | None:
        """Where to look from next: the free standpoint with a clear line to the detection,
        fresh against every look so far (much nearer or farther, or a clearly different side) and
        within a good view of it, that costs the fewest steps from ``robot`` (x, y, yaw):
        the turns to set off, the forward steps, the turns to face it. None where there
        is none: another look from a side already seen cannot tell a decoy from a real
        emergency, so the candidate cannot be confirmed (the callers drop it)."""
        r = self.rates
        tx, ty = ev.target
        here = (robot[0], robot[1])
        b0, d0 = _viewpoint(here, ev.target)
        turn = math.radians(turn_step_deg)
        room = grid.room_at(tx, ty)
        good = min(r.good_distance, max(self.closest_m, d0))
        options: list[tuple[float, float]] = []
        near = d0 - r.same_range_m - 0.2
        far = d0 + r.same_range_m + 0.2
        for dist in (near, good, 0.7 * good + 0.3 * self.closest_m, 0.5 * (good + far), far):
            if not self.closest_m <= dist <= r.good_distance + 0.5:
                continue
            options.append((b0, dist))
            for k in range(1, 12):
                for sign in (1.0, -1.0):
                    options.append((b0 + sign * math.radians(15.0 * k), dist))
        best: tuple[float, tuple[float, float]] | None = None
        for bearing, dist in options:
            x, y = tx + dist * math.cos(bearing), ty + dist * math.sin(bearing)
            # Fresh against every look, not only the "yes" ones: a verifier asked twice
            # about one view is not two independent answers.
            if not self.fresh(ev, (x, y), ev.views) or not grid.is_free(x, y, radius):
                continue
            if any(math.dist((x, y), b) < BLOCKED_NEAR_M for b in ev.blocked):
                continue
            # A line of sight: the map's obstacles include furniture the camera sees over
            # and what the detection lies on, so the last metre may cross them in its room.
            short = min(dist, 1.0 if grid.room_at(x, y) == room else 0.3)
            sx, sy = tx + short * math.cos(bearing), ty + short * math.sin(bearing)
            if dist > short and not grid.segment_clear((x, y), (sx, sy)):
                continue
            length = math.dist(here, (x, y))
            heading = math.atan2(y - robot[1], x - robot[0])
            face = math.atan2(ty - y, tx - x)
            turns = (abs(wrap(heading - robot[2])) + abs(wrap(face - heading))) / turn
            cost = turns + length / forward_m
            if not grid.segment_clear(here, (x, y), radius):
                cost *= 2.0  # a way round: likely longer
            if best is None or cost < best[0] - 1e-9:
                best = (cost, (x, y))
        return best[1] if best is not None else None

    def facing(self, robot: tuple[float, float], target: tuple[float, float]) -> float:
        """The heading that faces the detection from ``robot``."""
        return math.atan2(target[1] - robot[1], target[0] - robot[0])


FIRST_YES = ConfirmationPolicy(mode="count", views=1)
SEQUENTIAL = ConfirmationPolicy(mode="sequential")


def looking_at(
    grid: GridMap, x: float, y: float, yaw: float, reach_m: float = LOOK_REACH_M
) -> tuple[str | None, tuple[float, float]]:
    """The room and point the camera looks at: along the heading to a wall or ``reach_m``.

    A verifier that says *that* something is wrong, not where, is placed here; an
    alert names the room in front of the robot, which may differ from the room it
    is in (it saw the person through a door).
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

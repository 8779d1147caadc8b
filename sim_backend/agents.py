"""Baseline agents for the HomeEmergency benchmark.

Every agent acts only through ``world.step(action)`` (turn 15°, forward 0.15 m,
listen) within the episode's step budget, and identifies emergencies through one
harness shared with the tree: the world's verifier on the current view, and the
same :class:`~world_model.confirmation.ConfirmationPolicy` (step closer to what
was seen while far, else turn a little; four agreeing views) before it reports.
Moves are checked on the map before they are made, so the baselines never
collide; a refused move would still spend its step and be counted.

- ``df``: the research's privileged Direction Following: the pseudo-truth
  direction and the occupancy map only (no room map, no heatmap). It follows the
  direction through the local geometry, keeps the last heading when the sound
  stops, and explores the nearest frontier of what it has seen when stuck.
- ``sweep``: the map-aware yardstick that ignores the sound: drives to each room
  of the room map in a random order and scans it (sets the benchmark's difficulty).
- ``random``: a true random policy over the discrete actions (forward moves
  checked so it never collides).
- ``oracle``: drives the geodesic to the nearest good view of the source, faces it
  and verifies (an upper bound on AG SR).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from interfaces.angles import wrap
from sim_backend.episode import Episode
from sim_backend.metrics import EpisodeResult, nearest_view, result_from_world
from sim_backend.scene import Scene
from sim_backend.world import SimSettings, SimWorld, ViewVerdict
from world_model.confirmation import LOOK_AGAIN, REJECT, ConfirmationPolicy, looking_at
from world_model.maps import GridMap

AGENTS = ("df", "sweep", "random", "oracle", "ppo", "ffo")


@dataclass(frozen=True)
class BaselineSettings:
    verify_every: int = 12  # steps between verifications while moving
    listen_every: int = 20  # steps between listens (df)
    scan_turns: int = 24  # a 360° scan in 15° turns ...
    scan_verify_every: int = 3  # ... verifying every 45°
    lookahead_steps: int = 3  # df: a heading is open if this many steps ahead are clear
    stuck_window: int = 30  # df: steps without 0.3 m of progress mean "stuck"
    frontier_sight_m: float = 2.5  # df: floor within this of a look counts as seen
    max_idle: int = 2000  # decisions without a step before an agent is declared stuck
    learned_weights: str = ""  # ppo/ffo: folder with ppo.pt / ffo.pt ("" = the shipped ones)
    policy: ConfirmationPolicy = field(default_factory=ConfirmationPolicy)

    def __post_init__(self) -> None:
        for name in (
            "verify_every",
            "listen_every",
            "scan_turns",
            "scan_verify_every",
            "lookahead_steps",
            "stuck_window",
            "max_idle",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {getattr(self, name)}")


class AgentStuck(RuntimeError):
    """An agent made many decisions without spending a step: a bug, reported as an error."""


class _Done(Exception):
    """The episode is over for the agent: budget spent or an emergency confirmed."""


class _Body:
    """Moves and looks through the world's discrete actions, checking moves first."""

    def __init__(self, world: SimWorld, settings: BaselineSettings) -> None:
        self.w = world
        self.s = settings
        self.grid: GridMap = world.grid
        self.r = world.settings.robot_radius
        self.step_m = world.settings.forward_m
        self.turn = math.radians(world.settings.turn_deg)
        self.n_headings = max(1, round(2 * math.pi / self.turn))
        self.policy = settings.policy
        self.confirmed = False
        self.confirmed_room: str | None = None
        self.confirmed_point: tuple[float, float] | None = None
        self.since_verify = 0
        self.visited: set[str] = set()
        self.on_step: Callable[[], None] | None = None
        self._idle = 0
        self._idle_at = -1
        self.verify_while_moving = True
        self._reachable: NDArray[np.bool_] | None = None

    # --- primitive actions ----------------------------------------------------------

    def act(self, action: str) -> None:
        if self.w.budget_left <= 0:
            raise _Done
        self.w.step(action)  # a refused move spends its step; the world counts it
        self.since_verify += 1
        if self.on_step is not None:
            self.on_step()
        if self.w.budget_left <= 0:
            raise _Done

    def tick(self) -> None:
        """Called once per decision: every loop must spend a step or end."""
        if self.w.steps != self._idle_at:
            self._idle_at, self._idle = self.w.steps, 0
            return
        self._idle += 1
        if self._idle > self.s.max_idle:
            raise AgentStuck(
                f"{self._idle} decisions without a step at step {self.w.steps} "
                f"({self.w.x:.2f}, {self.w.y:.2f})"
            )

    def room(self) -> str | None:
        return self.grid.room_at(self.w.x, self.w.y)

    def clear_ahead(self, yaw: float, steps: int = 1) -> bool:
        x, y = self.w.x, self.w.y
        for _ in range(steps):
            nx, ny = x + self.step_m * math.cos(yaw), y + self.step_m * math.sin(yaw)
            if not self.grid.segment_clear((x, y), (nx, ny), self.r):
                return False
            x, y = nx, ny
        return True

    def headings(self) -> list[float]:
        """The yaws the robot can reach by whole turns from where it faces now."""
        return [wrap(self.w.yaw + k * self.turn) for k in range(self.n_headings)]

    def face(self, yaw: float) -> None:
        while True:
            d = wrap(yaw - self.w.yaw)
            if abs(d) <= self.turn / 2 + 1e-6:
                return
            self.act("turn_left" if d > 0 else "turn_right")

    def forward(self) -> bool:
        if not self.clear_ahead(self.w.yaw):
            return False
        self.act("forward")
        return True

    # --- verification ---------------------------------------------------------------

    def verify(self) -> bool:
        """Verify this view; a "yes" is a candidate the shared policy confirms or drops."""
        self.since_verify = 0
        v = self.w.verify()
        if not v.emergency:
            return False
        if self.policy.sequential:
            return self._confirm_sequential(v)
        _, seen = looking_at(self.grid, self.w.x, self.w.y, self.w.yaw)
        agreeing = 1
        while not self.policy.confirmed(agreeing):
            here = (self.w.x, self.w.y)
            if self.policy.should_approach(here, seen):
                # Straight ahead, where the camera looked, stopping short of it.
                n = int(self.policy.approach_distance(here, seen) / self.step_m + 1e-6)
                moved = False
                for _ in range(n):
                    if not self.forward():
                        break
                    moved = True
                if not moved:
                    self.act("turn_left")
            else:
                for _ in range(max(1, round(self.policy.turn_deg / math.degrees(self.turn)))):
                    self.act("turn_left")
            self.since_verify = 0
            again = self.w.verify()
            if not again.emergency or not self.policy.agrees(
                v.emergency_class, again.emergency_class
            ):
                return False
            agreeing += 1
        self.confirmed = True
        self.confirmed_room, self.confirmed_point = looking_at(
            self.grid, self.w.x, self.w.y, self.w.yaw
        )
        raise _Done

    def _confirm_sequential(self, first: ViewVerdict) -> bool:
        """The sequential test: go where the next look says most, face it, look again."""
        p = self.policy
        target = first.where or looking_at(self.grid, self.w.x, self.w.y, self.w.yaw)[1]
        ev = p.start((self.w.x, self.w.y), target)
        while (decision := p.decide(ev)) == LOOK_AGAIN:
            stand = p.next_view(
                ev,
                (self.w.x, self.w.y, self.w.yaw),
                self.grid,
                self.r,
                self.step_m,
                math.degrees(self.turn),
            )
            if stand is None:
                return False  # nowhere fresh to look from: it cannot be confirmed
            if math.dist(stand, (self.w.x, self.w.y)) > 0.1:
                # Verify only at the standpoint: the test judges the views it chose.
                moving, self.verify_while_moving = self.verify_while_moving, False
                try:
                    self.drive(self.field_to(*stand), tolerance=p.stand_tolerance_m)
                finally:
                    self.verify_while_moving = moving
            self.face(p.facing((self.w.x, self.w.y), target))
            self.since_verify = 0
            again = self.w.verify()
            agree = (
                again.emergency
                and p.agrees(first.emergency_class, again.emergency_class)
                and p.same_place(target, again.where)
            )
            ev = p.update(ev, (self.w.x, self.w.y), self.w.yaw, agree)
        if decision == REJECT:
            return False
        self.confirmed = True
        self.confirmed_point = target
        self.confirmed_room = (
            self.grid.room_at(*target) or looking_at(self.grid, self.w.x, self.w.y, self.w.yaw)[0]
        )
        raise _Done

    def maybe_verify(self) -> None:
        if self.verify_while_moving and self.since_verify >= self.s.verify_every:
            self.verify()

    def scan(self) -> None:
        """A 360° look in 15° turns, verifying every 45°."""
        room = self.room()
        if room is not None:
            self.visited.add(room)
        self.verify()
        for k in range(1, self.s.scan_turns + 1):
            self.act("turn_left")
            if k % self.s.scan_verify_every == 0 and k < self.s.scan_turns:
                self.verify()

    def enter_check(self) -> None:
        room = self.room()
        if room is not None and room not in self.visited:
            self.scan()

    # --- driving on a geodesic field -------------------------------------------------

    def field_to(self, x: float, y: float) -> NDArray[np.float64]:
        dist, _ = self.grid.distance_field(x, y, self.r)
        return dist

    def value(self, field: NDArray[np.float64], x: float, y: float) -> float:
        cell = self.grid.to_cell(x, y)
        if not self.grid.in_bounds(cell):
            return math.inf
        return float(field[cell])

    def drive(
        self,
        field: NDArray[np.float64],
        stop: Callable[[], bool] | None = None,
        tolerance: float = 0.2,
    ) -> bool:
        """Descend the field to its source; True when within ``tolerance`` m of it."""
        while True:
            self.tick()
            here = self.value(field, self.w.x, self.w.y)
            if here <= tolerance:
                return True
            if stop is not None and stop():
                return False
            best: tuple[float, float] | None = None
            for k, yaw in enumerate(self.headings()):
                turns = min(k, self.n_headings - k)
                for ahead in (1, 2, 3):
                    if not self.clear_ahead(yaw, ahead):
                        break
                    nx = self.w.x + ahead * self.step_m * math.cos(yaw)
                    ny = self.w.y + ahead * self.step_m * math.sin(yaw)
                    gain = (here - self.value(field, nx, ny)) / ahead
                    if gain > 0.02:
                        score = -gain + 0.01 * turns
                        if best is None or score < best[0]:
                            best = (score, yaw)
                        break
            if best is None:
                return False  # no heading makes progress: as near as the robot gets
            self.face(best[1])
            self.maybe_verify()
            if not self.forward():
                return False
            self.maybe_verify()

    # --- rooms -------------------------------------------------------------------------

    def room_goal(self, room_id: str) -> tuple[float, float] | None:
        """The most open free cell of a room (a good place to scan from)."""
        if self._reachable is None:
            self._reachable = np.isfinite(self.field_to(self.w.x, self.w.y))
        # Reachable cells only: a pocket walled in by furniture is no place to scan from.
        mask = self.grid.room_mask(room_id) & self.grid.free_for(self.r) & self._reachable
        if not mask.any():
            return None
        clearance = np.where(mask, self.grid.clearance(), -1.0)
        cell = np.unravel_index(int(np.argmax(clearance)), clearance.shape)
        return self.grid.to_world((int(cell[0]), int(cell[1])))

    def explore(
        self, order: Callable[[], list[str]], stop: Callable[[], bool] | None = None
    ) -> None:
        """Visit unvisited rooms in the given order, scanning each on entering it."""
        failed: set[str] = set()
        while True:
            self.tick()
            if stop is not None and stop():
                return
            todo = [r for r in order() if r not in self.visited and r not in failed]
            if not todo:
                return
            target = todo[0]
            goal = self.room_goal(target)
            if goal is None:
                failed.add(target)
                continue
            field = self.field_to(*goal)
            if not math.isfinite(self.value(field, self.w.x, self.w.y)):
                failed.add(target)
                continue

            def halt(target: str = target) -> bool:
                return bool(stop and stop()) or self._entered(target)

            self.drive(field, stop=halt)
            if self.room() == target and target not in self.visited:
                self.scan()
            if target not in self.visited:
                # Its goal reached (or not) without standing in it, as on a wide open
                # boundary: never retry a target that did not take the robot there.
                failed.add(target)

    def _entered(self, target: str) -> bool:
        room = self.room()
        if room is not None and room not in self.visited:
            # Any new room on the way gets its scan; the target stays the target.
            self.scan()
        return target in self.visited

    def nearest_rooms(self) -> list[str]:
        dist = self.field_to(self.w.x, self.w.y)
        out = []
        for rid in self.grid.room_ids:
            goal = self.room_goal(rid)
            if goal is not None:
                out.append((self.value(dist, *goal), rid))
        return [rid for d, rid in sorted(out) if math.isfinite(d)]


# --- the agents --------------------------------------------------------------------------


class _Seen:
    """df's own memory: the free floor it has been near (occupancy map only)."""

    def __init__(self, body: _Body) -> None:
        self.body = body
        g = body.grid
        self.free = g.free_for(body.r)
        self.seen = np.zeros(g.shape, dtype=bool)
        rows, cols = np.indices(g.shape)
        self._xs = g.origin[0] + (cols + 0.5) * g.resolution
        self._ys = g.origin[1] + (rows + 0.5) * g.resolution

    def mark(self) -> None:
        r = self.body.s.frontier_sight_m
        x, y = self.body.w.x, self.body.w.y
        self.seen |= (self._xs - x) ** 2 + (self._ys - y) ** 2 <= r * r

    def mark_and_go_on(self) -> bool:
        """A drive's stop test that only marks: the drive ends at its target or blocked."""
        self.mark()
        return False

    def nearest_unseen(self) -> NDArray[np.float64] | None:
        """The geodesic field to the nearest reachable free cell not yet seen."""
        b = self.body
        dist = b.field_to(b.w.x, b.w.y)
        todo = self.free & ~self.seen & np.isfinite(dist)
        if not todo.any():
            return None
        cell = np.unravel_index(int(np.argmin(np.where(todo, dist, np.inf))), dist.shape)
        goal = b.grid.to_world((int(cell[0]), int(cell[1])))
        return b.field_to(*goal)


def _run_df(body: _Body, world: SimWorld) -> None:
    s = body.s
    state: dict[str, float | None] = {"dir": None}
    seen = _Seen(body)

    def listen() -> float | None:
        body.act("listen")
        _, header = world.listen()
        d = header.privileged_direction
        if d is not None:
            state["dir"] = float(d)
        return None if d is None else float(d)

    def look_around() -> None:
        seen.mark()
        body.verify()
        for k in range(1, s.scan_turns + 1):
            body.act("turn_left")
            if k % s.scan_verify_every == 0 and k < s.scan_turns:
                body.verify()

    listen()
    look_around()
    # Follow the sound while it tells where it comes from; once silent, keep the last
    # heading until the way is closed, then explore the nearest unseen floor.
    progress: list[tuple[float, float]] = []
    since_listen = 0
    silent = False
    while state["dir"] is not None:
        body.tick()
        since_listen += 1
        if since_listen >= s.listen_every and not silent:
            since_listen = 0
            if listen() is None:
                silent = True
        direction = float(state["dir"])
        open_headings = [h for h in body.headings() if body.clear_ahead(h, s.lookahead_steps)]
        if not open_headings:
            open_headings = [h for h in body.headings() if body.clear_ahead(h, 1)]
        if not open_headings:
            break
        best = min(open_headings, key=lambda h: abs(wrap(h - direction)))
        limit = math.pi / 4 if silent else math.pi / 2
        if abs(wrap(best - direction)) > limit:
            break  # the sound's way is closed here: nothing local leads there
        body.face(best)
        if not body.forward():
            break
        seen.mark()
        body.maybe_verify()
        progress.append((world.x, world.y))
        if len(progress) > s.stuck_window:
            x0, y0 = progress[-s.stuck_window]
            if math.hypot(world.x - x0, world.y - y0) < 0.3:
                break
    # Direction spent or blocked: frontiers of the floor seen so far, nearest first.
    look_around()
    while True:
        body.tick()
        target = seen.nearest_unseen()
        if target is None:
            return
        before = body.w.steps
        body.drive(target, stop=seen.mark_and_go_on)
        seen.mark()
        if body.w.steps == before:
            # Could not move towards it: count it seen so the next frontier is tried.
            seen.seen |= np.isfinite(target) & (target <= 0.3)
        look_around()


def _run_oracle(body: _Body, world: SimWorld) -> None:
    s = world.settings
    goal = nearest_view(
        world.scene,
        world.grid,
        world.episode,
        body.r,
        world.camera,
        s.success_min_fraction,
        s.success_max_distance,
        s.turn_deg,
    )
    if goal is None:
        body.explore(body.nearest_rooms)
        return
    # It knows where to look: it verifies only once there.
    body.verify_while_moving = False
    body.drive(body.field_to(goal.x, goal.y), tolerance=0.1)
    # Onto the view pose itself: head for it in 0.15 m steps while that gets closer.
    for _ in range(12):
        body.tick()
        d = math.hypot(goal.x - world.x, goal.y - world.y)
        if d < 0.08:
            break
        body.face(math.atan2(goal.y - world.y, goal.x - world.x))
        nx = world.x + body.step_m * math.cos(world.yaw)
        ny = world.y + body.step_m * math.sin(world.yaw)
        if math.hypot(goal.x - nx, goal.y - ny) >= d or not body.forward():
            break
    body.face(goal.yaw)
    sx, sy = world.episode.source.position
    # The lattice of 15° turns and 0.15 m steps rarely lands on the view pose itself:
    # face the source and close in until the view is good.
    toward = body.field_to(sx, sy)
    for _ in range(40):
        body.tick()
        body.face(math.atan2(sy - world.y, sx - world.x))
        if world.seen_step is not None:
            break
        best = None
        here = body.value(toward, world.x, world.y)
        for yaw in body.headings():
            if body.clear_ahead(yaw):
                nx = world.x + body.step_m * math.cos(yaw)
                ny = world.y + body.step_m * math.sin(yaw)
                gain = here - body.value(toward, nx, ny)
                if gain > 0.0 and (best is None or gain > best[0]):
                    best = (gain, yaw)
        if best is None:
            break
        body.face(best[1])
        body.forward()
    for _ in range(4):
        body.face(math.atan2(sy - world.y, sx - world.x))
        body.verify()
        body.act("turn_left")


def _run_sweep(body: _Body, world: SimWorld, rng: np.random.Generator) -> None:
    rooms = list(world.grid.room_ids)
    order = [rooms[i] for i in rng.permutation(len(rooms))]
    body.scan()
    body.explore(lambda: order)


def _run_random(body: _Body, world: SimWorld, rng: np.random.Generator) -> None:
    """Uniform over the discrete actions; a forward into an obstacle is never chosen."""
    while True:
        body.tick()
        options = ["turn_left", "turn_right", "listen"]
        if body.clear_ahead(world.yaw):
            options.append("forward")
        body.act(options[int(rng.integers(len(options)))])
        body.maybe_verify()


def run_baseline(
    name: str,
    scene: Scene,
    episode: Episode,
    sim: SimSettings | None = None,
    grid: GridMap | None = None,
    settings: BaselineSettings | None = None,
) -> tuple[EpisodeResult, SimWorld]:
    """Run baseline ``name`` on one episode; deterministic for a given episode."""
    if name not in AGENTS:
        raise ValueError(f"agent: expected one of {', '.join(AGENTS)}, got {name!r}")
    t0 = time.perf_counter()
    world = SimWorld(scene, episode, sim, grid=grid)
    body = _Body(world, settings or BaselineSettings())
    rng = np.random.default_rng([episode.seed, 4242])
    try:
        if name == "df":
            _run_df(body, world)
        elif name == "oracle":
            _run_oracle(body, world)
        elif name == "sweep":
            _run_sweep(body, world, rng)
        elif name in ("ppo", "ffo"):
            from sim_backend.learned import agents as learned

            folder = Path(body.s.learned_weights) if body.s.learned_weights else None
            if name == "ppo":
                learned.run_ppo(body, world, rng, learned.weights_path("ppo", folder))
            else:
                learned.run_ffo(body, world, learned.weights_path("ffo", folder))
        else:
            _run_random(body, world, rng)
    except _Done:
        pass
    if body.confirmed:
        outcome = "alert"
    elif world.budget_left <= 0:
        outcome = "budget_exhausted"
    else:
        outcome = "all_clear"
    s = world.settings
    goal = nearest_view(
        scene,
        world.grid,
        episode,
        body.r,
        world.camera,
        s.success_min_fraction,
        s.success_max_distance,
        s.turn_deg,
    )
    result = result_from_world(
        world,
        name,
        outcome,
        body.confirmed,
        body.confirmed_room,
        time.perf_counter() - t0,
        goal,
        body.confirmed_point,
    )
    return result, world

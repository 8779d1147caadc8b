"""Benchmark measures: per-episode records and the research's aggregate metrics.

AG SR: the agent reached, by its own moves after the sound, a pose from which the
source fills a good view (≥ 4 % of the frame, ≤ 3 m, in line of sight), oracle
stopping. AG SPL: success × shortest / max(shortest, taken), where *taken* is the
path driven until that view and *shortest* the geodesic from the start to the
nearest such pose, searched over every candidate pose; the step SPL does the same
in actions (turns count). EDFNR: positives with no alert at the source (its room,
or within 1.5 m of it); an alert elsewhere is a miss and a false positive. EDFPR:
negatives reported. Falls and fires are reported separately, and positives and
negatives separately as well as together.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import MISSING, asdict, astuple, dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from interfaces.messages import EmergencyClass
from sim_backend import camera
from sim_backend.episode import Episode
from sim_backend.scene import Scene
from world_model.maps import GridMap

CLASSES = ("falls", "fires", "all")
ALERT_RADIUS = 1.5  # m: an alert within this of the source counts even from another room
Z95 = 1.959963984540054


@dataclass
class EpisodeResult:
    """What one agent did in one episode (one line of ``episodes.jsonl``)."""

    episode_id: str
    scene: str
    emergency_class: str
    positive: bool
    agent: str
    success: bool
    spl: float
    step_spl: float
    reported: bool
    reported_correct_room: bool
    detected: bool  # an alert at the source (its room, or within ALERT_RADIUS of it)
    false_alert: bool  # an alert anywhere else (a negative's, or a positive's elsewhere)
    steps: int
    collisions: int
    path_length: float
    shortest_path: float
    shortest_steps: int
    seen_step: int | None
    outcome: str
    verify_calls: int
    wall_s: float
    # First verifier call with the source in view, and first "yes" to it (None:
    # never). Absent from results written before they were recorded.
    looked_step: int | None = None
    yes_step: int | None = None
    # False for a result read from before they were recorded: its misses have no cause.
    looks_recorded: bool = field(default=True, compare=False, repr=False)

    def to_json(self) -> dict[str, Any]:
        doc = asdict(self)
        del doc["looks_recorded"]
        return doc

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> EpisodeResult:
        names = {f.name for f in fields(cls)}
        required = {f.name for f in fields(cls) if f.default is MISSING}
        missing = required - set(doc)
        if missing:
            raise ValueError(f"episode result: missing field(s) {', '.join(sorted(missing))}")
        kept = {k: doc[k] for k in names if k in doc and k != "looks_recorded"}
        return cls(**kept, looks_recorded="yes_step" in doc)


def spl(success: bool, shortest: float, taken: float) -> float:
    """Success weighted by path length: success × shortest / max(shortest, taken)."""
    if not success:
        return 0.0
    if not math.isfinite(shortest) or shortest < 0:
        return 0.0  # no good view exists from the start: nothing to weigh against
    denom = max(shortest, taken)
    return 1.0 if denom <= 0.0 else shortest / denom


# --- the shortest path to a view of the source -----------------------------------------


@dataclass(frozen=True)
class ViewGoal:
    """The nearest good-view pose (from the start), its geodesic length and action count."""

    x: float
    y: float
    yaw: float
    length: float
    steps: int


_VIEW_CACHE: dict[tuple[object, ...], ViewGoal | None] = {}
# The key in an episode's ``meta`` under which the generator stores the nearest good
# view it found (the search is most of a short episode's measuring cost).
VIEW_META = "nearest_view"


def _quantised_yaw(start_yaw: float, bearing: float, turn: float) -> float:
    k = round((bearing - start_yaw) / turn)
    return math.atan2(math.sin(start_yaw + k * turn), math.cos(start_yaw + k * turn))


def _turns(a: float, b: float, turn: float) -> int:
    d = math.atan2(math.sin(b - a), math.cos(b - a))
    return int(round(abs(d) / turn))


def path_actions(
    grid: GridMap,
    path: Sequence[tuple[float, float]],
    start_yaw: float,
    end_yaw: float,
    radius: float,
    forward_m: float = 0.15,
    turn: float = math.radians(15.0),
) -> int:
    """Discrete actions to follow a grid path: forward steps plus the turns between its
    straight legs (the path is cut into legs the robot can drive in a straight line)."""
    if len(path) < 2:
        return _turns(start_yaw, end_yaw, turn)
    legs = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not grid.segment_clear(path[i], path[j], radius):
            j = (i + j) // 2 if j - i > 8 else j - 1
        legs.append(path[j])
        i = j
    yaw = start_yaw
    steps = 0
    for p, q in zip(legs, legs[1:], strict=False):
        heading = math.atan2(q[1] - p[1], q[0] - p[0])
        steps += _turns(yaw, heading, turn) + int(math.ceil(math.dist(p, q) / forward_m - 1e-9))
        yaw = heading
    return steps + _turns(yaw, end_yaw, turn)


def nearest_view(
    scene: Scene,
    grid: GridMap,
    episode: Episode,
    radius: float = 0.25,
    cam: camera.CameraModel | None = None,
    min_fraction: float = 0.04,
    max_distance: float = 3.0,
    turn_deg: float = 15.0,
    spacing: float = 0.15,
) -> ViewGoal | None:
    """The reachable pose nearest the start (geodesically) with a good view of the source.

    Candidates are every reachable free cell within ``max_distance`` of the source's
    footprint with a wall-free line to it, taken in order of geodesic distance (one
    per ``spacing`` m); each is checked with the real camera test at the three
    headings the robot can reach (start yaw plus whole turns) nearest the source's
    bearing. None only when no candidate pose has a good view. Cached per episode;
    an answer the episode generator stored in ``meta`` (:func:`view_record`) is used
    when it was found under the same parameters and scene and its pose still passes.
    """
    key = (
        episode.id,
        episode.seed,
        episode.source.position,
        tuple(episode.start),
        round(radius, 4),
    )
    if key in _VIEW_CACHE:
        return _VIEW_CACHE[key]
    views = _ViewSearch(
        scene, grid, episode, radius, cam, min_fraction, max_distance, turn_deg, spacing
    )
    found = views.stored(episode.meta.get(VIEW_META)) or views.search()
    _VIEW_CACHE[key] = found
    if len(_VIEW_CACHE) > 4096:
        _VIEW_CACHE.pop(next(iter(_VIEW_CACHE)))
    return found


class _ViewSearch:
    """The candidate poses of a good-view search, one per ``spacing`` m bucket, in
    order of geodesic distance from the start."""

    def __init__(
        self,
        scene: Scene,
        grid: GridMap,
        episode: Episode,
        radius: float,
        cam: camera.CameraModel | None,
        min_fraction: float,
        max_distance: float,
        turn_deg: float,
        spacing: float = 0.15,
    ) -> None:
        self.scene, self.grid, self.episode, self.radius = scene, grid, episode, radius
        self.cam = cam or camera.CameraModel()
        self.coarse = camera.coarse_model(self.cam)
        self.min_fraction, self.max_distance = min_fraction, max_distance
        self.turn, self.spacing = math.radians(turn_deg), spacing
        self.item = camera.Item.from_source(episode.source, scene)
        dist, self.pred = grid.distance_field(episode.start[0], episode.start[1], radius)
        sx, sy = self.item.position
        rows, cols = np.nonzero(np.isfinite(dist))
        xs = grid.origin[0] + (cols + 0.5) * grid.resolution
        ys = grid.origin[1] + (rows + 0.5) * grid.resolution
        reach = max_distance + 0.5 * math.hypot(*self.item.size)
        near = (xs - sx) ** 2 + (ys - sy) ** 2 <= reach**2
        order = np.argsort(dist[rows[near], cols[near]], kind="stable")
        cx, cy = xs[near][order], ys[near][order]
        cr, cc = rows[near][order], cols[near][order]
        walls = camera.CameraScene.prepare(scene).walls
        clear = camera.wall_crossings(walls, np.stack([cx, cy], axis=-1), (sx, sy)) == 0
        cx, cy, cr, cc = cx[clear], cy[clear], cr[clear], cc[clear]
        # The first cell of each bucket (in geodesic order) stands for the bucket.
        cell = max(1, int(round(spacing / grid.resolution)))
        _, first = np.unique((cr // cell) * 1_000_003 + cc // cell, return_index=True)
        keep = np.sort(first)
        self.x, self.y = cx[keep].tolist(), cy[keep].tolist()
        self.r, self.c = cr[keep].tolist(), cc[keep].tolist()
        self.dist = dist

    def good_yaw(self, i: int) -> float | None:
        """A reachable heading from candidate ``i`` with a good view, if any."""
        x, y = self.x[i], self.y[i]
        if camera.footprint_distance(self.item, x, y) > self.max_distance:
            return None
        sx, sy = self.item.position
        base = _quantised_yaw(self.episode.start[2], math.atan2(sy - y, sx - x), self.turn)
        for k in (0, -1, 1):
            yaw = base + k * self.turn
            if camera.item_visible(
                self.scene,
                (x, y, yaw),
                self.item,
                self.cam,
                self.min_fraction,
                self.max_distance,
                coarse=self.coarse,
            ):
                return yaw
        return None

    def search(self) -> ViewGoal | None:
        for i in range(len(self.x)):
            yaw = self.good_yaw(i)
            if yaw is not None:
                return self.goal(i, yaw)
        return None

    def params(self) -> dict[str, Any]:
        """What the search's answer depends on: the episode's start and source, the
        scene, the map, the robot and the camera test (JSON-ready, compared as read)."""
        it = self.item
        return {
            "start": [float(v) for v in self.episode.start],
            "source": [*it.position, *it.size, it.base, it.height, it.yaw],
            "scene": camera.CameraScene.prepare(self.scene).digest,
            "resolution": self.grid.resolution,
            "radius": self.radius,
            "camera": list(astuple(self.cam)),
            "min_fraction": self.min_fraction,
            "max_distance": self.max_distance,
            "turn": round(self.turn, 9),
            "spacing": self.spacing,
        }

    def record(self, goal: ViewGoal) -> dict[str, Any]:
        """``goal`` as stored in an episode's ``meta`` by the episode generator."""
        return {"x": goal.x, "y": goal.y, "yaw": goal.yaw, "params": self.params()}

    def stored(self, doc: Any) -> ViewGoal | None:
        """The episode's stored answer, where it was made under the same parameters and
        its pose still has a good view (else None, and the search runs)."""
        if not isinstance(doc, dict) or doc.get("params") != self.params():
            return None
        try:
            x, y, yaw = float(doc["x"]), float(doc["y"]), float(doc["yaw"])
        except (KeyError, TypeError, ValueError):
            return None
        i = next((k for k, xy in enumerate(zip(self.x, self.y, strict=True)) if xy == (x, y)), None)
        if i is None or not camera.item_visible(
            self.scene, (x, y, yaw), self.item, self.cam, self.min_fraction, self.max_distance
        ):
            return None
        return self.goal(i, yaw)

    def goal(self, i: int, yaw: float) -> ViewGoal:
        r, c = self.r[i], self.c[i]
        path = self.grid.path_from_field(self.pred, self.radius, (int(r), int(c)))
        steps = path_actions(self.grid, path, self.episode.start[2], yaw, self.radius)
        return ViewGoal(self.x[i], self.y[i], yaw, float(self.dist[r, c]), steps)


def view_record(
    scene: Scene,
    grid: GridMap,
    episode: Episode,
    radius: float,
    cam: camera.CameraModel,
    min_fraction: float,
    max_distance: float,
    turn_deg: float,
) -> dict[str, Any] | None:
    """The nearest good view as the episode generator stores it in ``meta[VIEW_META]``
    (None: there is none), so that measuring an episode need not search again."""
    views = _ViewSearch(scene, grid, episode, radius, cam, min_fraction, max_distance, turn_deg)
    goal = views.search()
    return None if goal is None else views.record(goal)


def shortest_view_path(
    scene: Scene, grid: GridMap, episode: Episode, radius: float = 0.25
) -> float:
    """Geodesic length (m) from the start to the nearest good-view pose (inf if none)."""
    goal = nearest_view(scene, grid, episode, radius)
    return goal.length if goal is not None else math.inf


# --- aggregates ----------------------------------------------------------------------


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_ci(values: Sequence[float], z: float = Z95) -> tuple[float, float]:
    """Normal-approximation interval of a mean, clipped to [0, 1] (SPL lies there)."""
    n = len(values)
    if n == 0:
        return (0.0, 1.0)
    m = float(np.mean(values))
    if n == 1:
        return (m, m)
    half = z * float(np.std(values, ddof=1)) / math.sqrt(n)
    return (max(0.0, m - half), min(1.0, m + half))


def _rate(k: int, n: int) -> float:
    return k / n if n else math.nan


def _part(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    n = len(results)
    succ = sum(r.success for r in results)
    spls = [r.spl for r in results]
    step_spls = [r.step_spl for r in results]
    return {
        "n": n,
        "sr": _rate(succ, n),
        "sr_ci": list(wilson(succ, n)),
        "spl": float(np.mean(spls)) if n else math.nan,
        "spl_ci": list(mean_ci(spls)),
        "step_spl": float(np.mean(step_spls)) if n else math.nan,
        "step_spl_ci": list(mean_ci(step_spls)),
    }


def aggregate_one(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    n = len(results)
    pos = [r for r in results if r.positive]
    neg = [r for r in results if not r.positive]
    fn = sum(not r.detected for r in pos)
    alerted = [r.steps for r in pos if r.detected]
    fp = sum(r.reported for r in neg)
    whole = _part(results)
    out: dict[str, Any] = {
        **whole,
        "n_positive": len(pos),
        "n_negative": len(neg),
        "positive": _part(pos),
        "negative": _part(neg),
        "edfnr": _rate(fn, len(pos)),
        "edfnr_ci": list(wilson(fn, len(pos))),
        "edfpr": _rate(fp, len(neg)),
        "edfpr_ci": list(wilson(fp, len(neg))),
        # Positives whose alert named the wrong place: misses and false positives both.
        "misplaced_alerts": sum(r.reported and not r.detected for r in pos),
        "correct_room_rate": _rate(sum(r.reported_correct_room for r in pos), len(pos)),
        "collisions": sum(r.collisions for r in results),
        "collisions_per_episode": _rate(sum(r.collisions for r in results), n),
        "mean_steps": float(np.mean([r.steps for r in results])) if n else math.nan,
        # An episode ends at its alert: steps of the detected positives.
        "mean_steps_to_alert": float(np.mean(alerted)) if alerted else math.nan,
    }
    return out


def aggregate(results: Iterable[EpisodeResult]) -> dict[str, dict[str, Any]]:
    """Per class (``falls``, ``fires``, ``all``): SR, SPL, EDFNR, EDFPR, counts, 95 % CIs."""
    rs = list(results)
    return {
        "falls": aggregate_one([r for r in rs if r.emergency_class == EmergencyClass.FALL]),
        "fires": aggregate_one([r for r in rs if r.emergency_class == EmergencyClass.FIRE]),
        "all": aggregate_one(rs),
    }


def result_from_world(
    world: Any,
    agent: str,
    outcome: str,
    reported: bool,
    reported_room: str | None,
    wall_s: float,
    goal: ViewGoal | None,
    reported_position: tuple[float, float] | None = None,
) -> EpisodeResult:
    """An :class:`EpisodeResult` from a finished :class:`~sim_backend.world.SimWorld`.

    ``goal`` is the nearest good view (:func:`nearest_view`); an alert is a detection
    only in the source's room or within :data:`ALERT_RADIUS` of the source.
    """
    ep: Episode = world.episode
    success = world.seen_step is not None
    seen_len = world.seen_path_length
    taken = float(seen_len) if seen_len is not None else float(world.path_length)
    shortest = goal.length if goal is not None else math.inf
    shortest_steps = goal.steps if goal is not None else -1
    taken_steps = int(world.seen_step) if world.seen_step is not None else int(world.steps)
    if success and goal is not None and shortest > taken:
        # The driven path reached a good view, so it bounds the shortest (the grid
        # geodesic overestimates a straight drive by up to 8 %).
        shortest = taken
    if success and goal is not None and shortest_steps > taken_steps:
        shortest_steps = taken_steps
    at_source = False
    if reported and ep.positive:
        near = (
            reported_position is not None
            and math.dist(reported_position, ep.source.position) <= ALERT_RADIUS
        )
        at_source = reported_room == ep.source.room or near
    return EpisodeResult(
        episode_id=ep.id,
        scene=ep.scene,
        emergency_class=ep.emergency_class,
        positive=ep.positive,
        agent=agent,
        success=success,
        spl=spl(success, shortest, taken),
        step_spl=spl(success, float(shortest_steps), float(taken_steps))
        if shortest_steps >= 0
        else 0.0,
        reported=reported,
        reported_correct_room=bool(reported and ep.positive and reported_room == ep.source.room),
        detected=at_source,
        false_alert=bool(reported and not at_source),
        steps=int(world.steps),
        collisions=int(world.collisions),
        path_length=round(float(world.path_length), 4),
        shortest_path=round(shortest, 4) if math.isfinite(shortest) else -1.0,
        shortest_steps=int(shortest_steps),
        seen_step=world.seen_step,
        outcome=outcome,
        verify_calls=int(world.verify_calls),
        wall_s=round(wall_s, 4),
        looked_step=world.looked_step,
        yes_step=world.yes_step,
    )


# --- why emergencies were missed ------------------------------------------------------

# Causes of a missed emergency, in the order a search meets them.
MISS_CAUSES = (
    ("unheard", "never heard: no search started"),
    ("never_in_view_budget", "never in view: the step budget ran out first"),
    ("never_in_view_ended", "never in view: the search ended without it"),
    ("verifier", "in view, but the verifier never said yes"),
    ("not_confirmed", "a yes that confirmation did not follow"),
    ("alert_elsewhere", "alert raised elsewhere"),
)
_CLASS_NAMES: dict[str, str] = {EmergencyClass.FALL: "falls", EmergencyClass.FIRE: "fires"}


def miss_cause(r: EpisodeResult) -> str | None:
    """Why a positive episode ended without an alert at the source; None if it had one
    (or is a negative)."""
    if not r.positive or r.detected:
        return None
    if r.reported:
        return "alert_elsewhere"
    if r.outcome == "failed":
        return "unheard"
    if r.looked_step is None:
        return "never_in_view_budget" if r.outcome == "budget_exhausted" else "never_in_view_ended"
    if r.yes_step is None:
        return "verifier"
    return "not_confirmed"


def failure_breakdown(results: Sequence[EpisodeResult]) -> dict[str, dict[str, dict[str, int]]]:
    """Missed emergencies per agent and class, counted by :func:`miss_cause`."""
    out: dict[str, dict[str, dict[str, int]]] = {}
    for r in results:
        cause = miss_cause(r) if r.looks_recorded else None
        if cause is None:
            continue
        cls = out.setdefault(r.agent, {}).setdefault(
            _CLASS_NAMES.get(r.emergency_class, r.emergency_class),
            {c: 0 for c, _ in MISS_CAUSES},
        )
        cls[cause] += 1
    return out


def breakdown_table(results: Sequence[EpisodeResult]) -> str:
    """A Markdown table: one row per agent and class, one column per cause."""
    counts = failure_breakdown(results)
    positives: dict[tuple[str, str], int] = {}
    unrecorded: set[tuple[str, str]] = set()
    for r in results:
        if r.positive:
            key = (r.agent, _CLASS_NAMES.get(r.emergency_class, r.emergency_class))
            positives[key] = positives.get(key, 0) + 1
            if not r.looks_recorded:
                unrecorded.add(key)
    head = ["agent", "class", "positives", "missed", *[label for _, label in MISS_CAUSES]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for agent in sorted({a for a, _ in positives}):
        for cls in ("falls", "fires"):
            n = positives.get((agent, cls), 0)
            if not n:
                continue
            row = counts.get(agent, {}).get(cls, {c: 0 for c, _ in MISS_CAUSES})
            cells = [agent, cls, str(n), str(sum(row.values()))]
            if (agent, cls) in unrecorded:
                cells[3] = "not recorded"
                cells += ["–"] * len(MISS_CAUSES)
            else:
                cells += [str(row[c]) for c, _ in MISS_CAUSES]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# --- the headline ratios against a baseline and the oracle -------------------------------

# (label, class, measure, against, target, "ge"/"le"): ``ours`` over ``df`` for AG SR and
# EDFNR (the research: falls 0.75/0.57 and 0.20/0.53, fires 0.86/0.72 and 0.31/0.47),
# its EDFPR, and its AG SPL over the oracle's.
TARGETS: tuple[tuple[str, str, str, str, float, str], ...] = (
    ("falls AG SR ÷ df", "falls", "sr", "base", 1.35, "ge"),
    ("falls EDFNR ÷ df", "falls", "edfnr", "base", 0.35, "le"),
    ("fires AG SR ÷ df", "fires", "sr", "base", 1.20, "ge"),
    ("fires EDFNR ÷ df", "fires", "edfnr", "base", 0.60, "le"),
    ("EDFPR", "all", "edfpr", "", 0.03, "le"),
    ("falls AG SPL ÷ oracle SPL", "falls", "spl", "oracle", 0.70, "ge"),
    ("fires AG SPL ÷ oracle SPL", "fires", "spl", "oracle", 0.70, "ge"),
)


def _measure(kind: str, rows: NDArray[np.float64], pos: NDArray[np.bool_]) -> NDArray[np.float64]:
    """One measure per bootstrap row: ``rows`` (resamples × episodes) of per-episode values."""
    if kind in ("sr", "spl"):
        out: NDArray[np.float64] = rows.mean(axis=1)
        return out
    # edfnr counts misses over positives, edfpr reports over negatives.
    mask = pos if kind == "edfnr" else ~pos
    n = mask.sum(axis=1)
    return np.where(n > 0, (rows * mask).sum(axis=1) / np.maximum(n, 1), np.nan)


def _per_episode(r: EpisodeResult, kind: str) -> float:
    if kind == "sr":
        return float(r.success)
    if kind == "spl":
        return r.spl
    if kind == "edfnr":
        return float(r.positive and not r.detected)
    return float(not r.positive and r.reported)


def targets_table(
    results: Sequence[EpisodeResult],
    agent: str = "ours",
    base: str = "df",
    oracle: str = "oracle",
    n_boot: int = 2000,
    seed: int = 0,
) -> str:
    """The headline measures of ``agent`` against ``base`` and ``oracle`` on the episodes
    all three ran, each with a 95 % interval from a paired bootstrap over episodes
    (resampled within each class, the same draw for every agent), and its target."""
    by: dict[str, dict[str, EpisodeResult]] = {}
    for r in results:
        by.setdefault(r.agent, {})[r.episode_id] = r
    for name in (agent, base, oracle):
        if name not in by:
            raise ValueError(f"no results for agent {name!r} (have: {', '.join(sorted(by))})")
    common = sorted(set(by[agent]) & set(by[base]) & set(by[oracle]))
    if not common:
        raise ValueError(f"no episodes that {agent}, {base} and {oracle} all ran")
    rng = np.random.default_rng(seed)
    draws: dict[str, NDArray[np.int64]] = {}
    ids: dict[str, list[str]] = {}
    for cls in ("falls", "fires"):
        ids[cls] = [e for e in common if _CLASS_NAMES.get(by[agent][e].emergency_class) == cls]
        draws[cls] = rng.integers(0, len(ids[cls]), size=(n_boot, len(ids[cls])))
    # "all": both classes' draws side by side, so each keeps its own size.
    ids["all"] = ids["falls"] + ids["fires"]
    draws["all"] = np.hstack([draws["falls"], draws["fires"] + len(ids["falls"])])

    def values(name: str, cls: str, kind: str) -> tuple[float, NDArray[np.float64]]:
        rs = [by[name][e] for e in ids[cls]]
        v = np.array([_per_episode(r, kind) for r in rs])
        pos = np.array([r.positive for r in rs])
        whole = float(_measure(kind, v[None, :], pos[None, :])[0])
        return whole, _measure(kind, v[draws[cls]], pos[draws[cls]])

    lines = [
        f"| measure | {agent} | against | ratio [95 % interval] | target | met |",
        "|---|---|---|---|---|---|",
    ]
    for label, cls, kind, against, target, sense in TARGETS:
        if not ids[cls]:
            continue
        mine, mine_b = values(agent, cls, kind)
        if against:
            other = base if against == "base" else oracle
            theirs, theirs_b = values(other, cls, kind)
            with np.errstate(divide="ignore", invalid="ignore"):
                value = mine / theirs if theirs else math.nan
                boot = mine_b / theirs_b
            vs = f"{other} {theirs:.3f}"
        else:
            value, boot, vs = mine, mine_b, "–"
        lo, hi = np.nanpercentile(boot, [2.5, 97.5])
        met = value >= target if sense == "ge" else value <= target
        sign = "≥" if sense == "ge" else "≤"
        lines.append(
            f"| {label} | {mine:.3f} | {vs} | {value:.2f} [{lo:.2f}, {hi:.2f}] | "
            f"{sign} {target:.2f} | {'yes' if met else 'no'} |"
        )
    n = {c: len(ids[c]) for c in ("falls", "fires")}
    lines.append("")
    lines.append(
        f"{n['falls']} falls and {n['fires']} fires episodes that {agent}, {base} and {oracle} "
        f"all ran; {n_boot} paired bootstrap draws."
    )
    return "\n".join(lines)

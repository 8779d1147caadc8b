"""Benchmark measures: per-episode records and the research's aggregate metrics.

AG SR: the source was seen (≥ 1 % of a frame, ≤ 5 m, line of sight) at some
step, oracle stopping. AG SPL: success × shortest / max(shortest, taken), where
*taken* is the path driven until the source was first seen and *shortest* the
geodesic from the start to the nearest pose that sees it. EDFNR: positives not
reported; EDFPR: negatives reported. Falls and fires are reported separately.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from interfaces.messages import EmergencyClass
from sim_backend import camera
from sim_backend.episode import Episode
from sim_backend.scene import Scene
from world_model.maps import GridMap

CLASSES = ("falls", "fires", "all")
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
    reported: bool
    reported_correct_room: bool
    steps: int
    collisions: int
    path_length: float
    shortest_path: float
    seen_step: int | None
    outcome: str
    verify_calls: int
    wall_s: float

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> EpisodeResult:
        names = {f.name for f in fields(cls)}
        missing = names - set(doc)
        if missing:
            raise ValueError(f"episode result: missing field(s) {', '.join(sorted(missing))}")
        return cls(**{k: doc[k] for k in names})


def spl(success: bool, shortest: float, taken: float) -> float:
    """Success weighted by path length: success × shortest / max(shortest, taken)."""
    if not success:
        return 0.0
    if not math.isfinite(shortest):
        return 0.0
    denom = max(shortest, taken)
    return 1.0 if denom <= 0.0 else shortest / denom


# --- the shortest path to a view of the source -----------------------------------------


@dataclass(frozen=True)
class ViewGoal:
    """The nearest pose (from the start) that sees the source, and its geodesic length."""

    x: float
    y: float
    yaw: float
    length: float


_VIEW_CACHE: dict[tuple[str, int, float], ViewGoal | None] = {}


def _quantised_yaw(start_yaw: float, bearing: float, turn: float) -> float:
    k = round((bearing - start_yaw) / turn)
    return math.atan2(math.sin(start_yaw + k * turn), math.cos(start_yaw + k * turn))


def nearest_view(
    scene: Scene,
    grid: GridMap,
    episode: Episode,
    radius: float = 0.25,
    cam: camera.CameraModel | None = None,
    min_fraction: float = 0.01,
    max_distance: float = 5.0,
    turn_deg: float = 15.0,
    max_checks: int = 24,
) -> ViewGoal | None:
    """The free pose nearest the start (geodesically) from which the source is visible.

    Candidates are free cells within ``max_distance`` of the source's footprint
    with a wall-free line to it, taken in order of geodesic distance and spread
    out (one per 0.3 m); each is checked with the real camera test facing the
    source at a heading the robot can reach (start yaw plus whole turns).
    Cached per episode.
    """
    key = (episode.id, episode.seed, round(radius, 4))
    if key in _VIEW_CACHE:
        return _VIEW_CACHE[key]
    cam = cam or camera.CameraModel()
    item = camera.Item.from_source(episode.source, scene)
    dist, _ = grid.distance_field(episode.start[0], episode.start[1], radius)
    sx, sy = item.position
    rows, cols = np.nonzero(np.isfinite(dist))
    xs = grid.origin[0] + (cols + 0.5) * grid.resolution
    ys = grid.origin[1] + (rows + 0.5) * grid.resolution
    # Footprint distance ≤ centre distance; a generous centre bound keeps the set small.
    reach = max_distance + 0.5 * math.hypot(*item.size)
    near = (xs - sx) ** 2 + (ys - sy) ** 2 <= reach**2
    order = np.argsort(dist[rows[near], cols[near]], kind="stable")
    cand_x, cand_y = xs[near][order], ys[near][order]
    cand_d = dist[rows[near], cols[near]][order]
    walls = camera.CameraScene.prepare(scene).walls
    clear = camera.wall_crossings(walls, np.stack([cand_x, cand_y], axis=-1), (sx, sy)) == 0
    cand_x, cand_y, cand_d = cand_x[clear], cand_y[clear], cand_d[clear]
    coarse = camera.coarse_model(cam)
    turn = math.radians(turn_deg)
    tested: list[tuple[float, float]] = []
    found: ViewGoal | None = None
    for x, y, d in zip(cand_x.tolist(), cand_y.tolist(), cand_d.tolist(), strict=True):
        if len(tested) >= max_checks:
            break
        if any((x - tx) ** 2 + (y - ty) ** 2 < 0.09 for tx, ty in tested):
            continue
        if camera.footprint_distance(item, x, y) > max_distance:
            continue
        tested.append((x, y))
        yaw = _quantised_yaw(episode.start[2], math.atan2(sy - y, sx - x), turn)
        pose = (x, y, yaw)
        if camera.item_visible(scene, pose, item, cam, min_fraction, max_distance, coarse=coarse):
            found = ViewGoal(x, y, yaw, float(d))
            break
    _VIEW_CACHE[key] = found
    if len(_VIEW_CACHE) > 4096:
        _VIEW_CACHE.pop(next(iter(_VIEW_CACHE)))
    return found


def shortest_view_path(
    scene: Scene, grid: GridMap, episode: Episode, radius: float = 0.25
) -> float:
    """Geodesic length (m) from the start to the nearest pose that sees the source (inf if none)."""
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


def aggregate_one(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    n = len(results)
    succ = sum(r.success for r in results)
    spls = [r.spl for r in results]
    pos = [r for r in results if r.positive]
    neg = [r for r in results if not r.positive]
    fn = sum(not r.reported for r in pos)
    alerted = [r.steps for r in pos if r.reported]
    fp = sum(r.reported for r in neg)
    return {
        "n": n,
        "n_positive": len(pos),
        "n_negative": len(neg),
        "sr": _rate(succ, n),
        "sr_ci": list(wilson(succ, n)),
        "spl": float(np.mean(spls)) if n else math.nan,
        "spl_ci": list(mean_ci(spls)),
        "edfnr": _rate(fn, len(pos)),
        "edfnr_ci": list(wilson(fn, len(pos))),
        "edfpr": _rate(fp, len(neg)),
        "edfpr_ci": list(wilson(fp, len(neg))),
        "correct_room_rate": _rate(sum(r.reported_correct_room for r in pos), len(pos)),
        "collisions": sum(r.collisions for r in results),
        "mean_steps": float(np.mean([r.steps for r in results])) if n else math.nan,
        # An episode ends at its alert: steps of the reported positives.
        "mean_steps_to_alert": float(np.mean(alerted)) if alerted else math.nan,
    }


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
    shortest: float,
) -> EpisodeResult:
    """An :class:`EpisodeResult` from a finished :class:`~sim_backend.world.SimWorld`."""
    ep: Episode = world.episode
    success = world.seen_step is not None
    seen_len = world.seen_path_length
    taken = float(seen_len) if seen_len is not None else float(world.path_length)
    if success and not shortest <= taken:
        # The driven path itself reaches a view, so the true shortest is at most its length
        # (the grid geodesic overestimates by up to 8 %, and the candidate search is sampled).
        shortest = taken
    return EpisodeResult(
        episode_id=ep.id,
        scene=ep.scene,
        emergency_class=ep.emergency_class,
        positive=ep.positive,
        agent=agent,
        success=success,
        spl=spl(success, shortest, taken),
        reported=reported,
        reported_correct_room=bool(reported and ep.positive and reported_room == ep.source.room),
        steps=int(world.steps),
        collisions=int(world.collisions),
        path_length=round(float(world.path_length), 4),
        shortest_path=round(shortest, 4) if math.isfinite(shortest) else -1.0,
        seen_step=world.seen_step,
        outcome=outcome,
        verify_calls=int(world.verify_calls),
        wall_s=round(wall_s, 4),
    )

"""Benchmark metrics: the research's formulas on hand-built cases."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from robot_app.demo import demo_episode, example_scene_path
from sim_backend.episode import Episode
from sim_backend.metrics import (
    EpisodeResult,
    aggregate,
    result_from_world,
    shortest_view_path,
    spl,
    targets_table,
    wilson,
)
from sim_backend.raster import rasterize
from sim_backend.scene import Scene, load_scene
from sim_backend.world import SimWorld
from world_model.maps import GridMap


def _result(
    cls: str,
    positive: bool,
    success: bool,
    reported: bool,
    s: float = 0.0,
    steps: int = 100,
    collisions: int = 0,
    detected: bool | None = None,
) -> EpisodeResult:
    at_source = (reported and positive) if detected is None else detected
    return EpisodeResult(
        episode_id=f"e{id(object())}",
        scene="s.json",
        emergency_class=cls,
        positive=positive,
        agent="a",
        success=success,
        spl=s,
        step_spl=s,
        reported=reported,
        reported_correct_room=reported and positive,
        detected=at_source,
        false_alert=reported and not at_source,
        steps=steps,
        collisions=collisions,
        path_length=1.0,
        shortest_path=1.0,
        shortest_steps=10,
        seen_step=1 if success else None,
        outcome="alert" if reported else "all_clear",
        verify_calls=3,
        wall_s=0.1,
    )


def test_spl_is_success_times_shortest_over_the_longer_path() -> None:
    assert spl(True, 4.0, 8.0) == pytest.approx(0.5)
    assert spl(True, 4.0, 3.0) == pytest.approx(1.0)  # never above 1
    assert spl(False, 4.0, 4.0) == 0.0
    assert spl(True, 0.0, 0.0) == 1.0  # seen from the start
    # No good view exists (or none was found): never 1 by default.
    assert spl(True, math.inf, 3.0) == 0.0


def test_wilson_interval_matches_a_hand_computed_case() -> None:
    lo, hi = wilson(8, 10)
    # p = 0.8, n = 10, z = 1.96: centre 0.7166, half-width 0.2262.
    assert lo == pytest.approx(0.4902, abs=1e-3)
    assert hi == pytest.approx(0.9433, abs=1e-3)
    assert wilson(0, 0) == (0.0, 1.0)
    lo0, hi0 = wilson(0, 20)
    assert lo0 == 0.0 and 0.0 < hi0 < 0.2


def test_aggregate_rates_per_class() -> None:
    rs = [
        # falls: 2 positives (one reported), 2 negatives (one reported)
        _result("fall", True, True, True, 0.8, collisions=1),
        _result("fall", True, False, False, 0.0),
        _result("fall", False, True, True, 0.5),
        _result("fall", False, False, False, 0.0, collisions=2),
        # fires: 1 positive reported, 1 negative not reported
        _result("fire", True, True, True, 1.0),
        _result("fire", False, True, False, 0.6),
    ]
    agg = aggregate(rs)
    f = agg["falls"]
    assert f["n"] == 4 and f["sr"] == pytest.approx(0.5)
    assert f["spl"] == pytest.approx((0.8 + 0.5) / 4)
    assert f["edfnr"] == pytest.approx(0.5) and f["edfpr"] == pytest.approx(0.5)
    assert f["collisions"] == 3 and f["mean_steps"] == pytest.approx(100.0)
    assert f["sr_ci"][0] < 0.5 < f["sr_ci"][1]
    assert agg["fires"]["edfnr"] == 0.0 and agg["fires"]["edfpr"] == 0.0
    assert agg["fires"]["sr"] == 1.0
    assert agg["all"]["n"] == 6 and agg["all"]["sr"] == pytest.approx(4 / 6)
    assert agg["all"]["edfnr"] == pytest.approx(1 / 3)


def test_an_alert_elsewhere_is_a_miss_and_positives_and_negatives_are_split() -> None:
    rs = [
        _result("fall", True, True, True, 0.8),
        # Reported, but in another room and far from the source: missed.
        _result("fall", True, True, True, 0.6, detected=False),
        _result("fall", False, False, False, 0.0),
        _result("fall", False, True, False, 0.4),
    ]
    f = aggregate(rs)["falls"]
    assert f["edfnr"] == pytest.approx(0.5)
    assert f["misplaced_alerts"] == 1
    assert f["positive"]["sr"] == 1.0 and f["negative"]["sr"] == pytest.approx(0.5)
    assert f["positive"]["spl"] == pytest.approx(0.7)
    assert f["negative"]["step_spl"] == pytest.approx(0.2)


def test_aggregate_of_nothing_is_nan_not_an_error() -> None:
    agg = aggregate([])
    assert agg["all"]["n"] == 0 and math.isnan(agg["all"]["sr"])


def test_result_round_trips_through_json() -> None:
    r = _result("fire", True, True, True, 0.7)
    assert EpisodeResult.from_json(r.to_json()) == r
    doc = r.to_json()
    del doc["spl"]
    with pytest.raises(ValueError, match="spl"):
        EpisodeResult.from_json(doc)


@pytest.fixture(scope="module")
def home() -> tuple[Scene, GridMap]:
    scene = load_scene(example_scene_path())
    return scene, rasterize(scene, 0.05)


def _good_view_start(scene: Scene, grid: GridMap, ep: Episode) -> Episode | None:
    """A start about 1.3 m from the person, facing it, with a good view of it."""
    sx, sy = ep.source.position
    for k in range(16):
        a = k * math.pi / 8
        x, y = sx + 1.3 * math.cos(a), sy + 1.3 * math.sin(a)
        if grid.is_free(x, y, 0.25):
            cand = replace(ep, id=f"near-{k}", start=(x, y, a + math.pi))
            if SimWorld(scene, cand, grid=grid).good_view():
                return cand
    return None


def test_shortest_view_path_is_zero_when_seen_from_the_start(home: tuple[Scene, GridMap]) -> None:
    scene, grid = home
    near = _good_view_start(scene, grid, demo_episode(positive=True))
    assert near is not None
    assert shortest_view_path(scene, grid, near) == pytest.approx(0.0, abs=1e-6)
    # The start pose does not count as success: the agent must get there by its moves.
    assert SimWorld(scene, near, grid=grid).seen_step is None


def test_nearest_view_is_a_good_view_within_three_metres(home: tuple[Scene, GridMap]) -> None:
    from sim_backend import camera
    from sim_backend.metrics import nearest_view

    scene, grid = home
    ep = demo_episode(positive=True)
    goal = nearest_view(scene, grid, ep)
    assert goal is not None and goal.steps >= goal.length / 0.15
    w = SimWorld(scene, replace(ep, start=(goal.x, goal.y, goal.yaw)), grid=grid)
    assert w.good_view()
    assert camera.footprint_distance(w.source_item, goal.x, goal.y) <= 3.0


def test_shortest_view_path_is_at_least_the_gap_to_the_view_range(
    home: tuple[Scene, GridMap],
) -> None:
    scene, grid = home
    ep = demo_episode(positive=True)  # living room start, person in the office
    d = shortest_view_path(scene, grid, ep)
    sx, sy = ep.source.position
    straight = math.dist(ep.start[:2], (sx, sy))
    assert math.isfinite(d)
    assert straight - 3.0 - 1.0 <= d <= 3 * straight


def test_spl_from_a_world_uses_the_path_until_first_seen(home: tuple[Scene, GridMap]) -> None:
    from sim_backend.metrics import ViewGoal

    scene, grid = home
    ep = demo_episode(positive=True)
    w = SimWorld(scene, ep, grid=grid)
    w.seen_step, w.seen_path_length, w.path_length = 80, 6.0, 9.0
    goal = ViewGoal(0.0, 0.0, 0.0, 3.0, 40)
    r = result_from_world(w, "x", "alert", True, "office", 0.1, goal)
    assert r.success and r.spl == pytest.approx(0.5) and r.step_spl == pytest.approx(0.5)
    assert r.reported_correct_room and r.detected
    # An estimate longer than the driven path is clamped: that path reached a view.
    r2 = result_from_world(w, "x", "alert", True, "kitchen", 0.1, ViewGoal(0, 0, 0, 7.5, 90))
    assert r2.spl == pytest.approx(1.0) and not r2.reported_correct_room
    # An alert in another room counts when it is within 1.5 m of the source ...
    near = (ep.source.position[0] + 1.0, ep.source.position[1])
    r3 = result_from_world(w, "x", "alert", True, "kitchen", 0.1, goal, near)
    assert r3.detected and not r3.false_alert
    # ... and is a miss and a false positive when it is not.
    assert not r2.detected and r2.false_alert
    # No good view at all: no SPL of 1 by default.
    r4 = result_from_world(w, "x", "alert", True, "office", 0.1, None)
    assert r4.spl == 0.0 and r4.step_spl == 0.0


def test_missed_emergencies_are_counted_by_cause(tmp_path: Path) -> None:
    from sim_backend.bench.runner import breakdown_report
    from sim_backend.metrics import breakdown_table, failure_breakdown, miss_cause

    found = _result("fall", True, True, True)
    elsewhere = _result("fall", True, True, True, detected=False)
    unheard = replace(_result("fall", True, False, False), outcome="failed")
    out_of_time = replace(_result("fall", True, False, False), outcome="budget_exhausted")
    ended = _result("fall", True, False, False)
    missed_by_vlm = replace(_result("fire", True, True, False), looked_step=30)
    dropped = replace(_result("fire", True, True, False), looked_step=30, yes_step=31)
    negative = _result("fall", False, False, False)
    rs = [found, elsewhere, unheard, out_of_time, ended, missed_by_vlm, dropped, negative]
    assert [miss_cause(r) for r in rs] == [
        None,
        "alert_elsewhere",
        "unheard",
        "never_in_view_budget",
        "never_in_view_ended",
        "verifier",
        "not_confirmed",
        None,
    ]
    counts = failure_breakdown(rs)["a"]
    assert sum(counts["falls"].values()) == 4 and sum(counts["fires"].values()) == 2
    table = breakdown_table(rs)
    assert "| a | falls | 5 | 4 | 1 | 1 | 1 | 0 | 0 | 1 |" in table
    assert "| a | fires | 2 | 2 | 0 | 0 | 0 | 1 | 1 | 0 |" in table
    # From a run folder; one written before the looks were recorded is refused.
    (tmp_path / "episodes.jsonl").write_text(
        "".join(json.dumps(r.to_json()) + "\n" for r in rs), encoding="utf-8"
    )
    assert "| a | fires | 2 | 2 |" in breakdown_report([tmp_path])
    old = tmp_path / "old"
    old.mkdir()
    doc = found.to_json()
    del doc["looked_step"], doc["yes_step"]
    (old / "episodes.jsonl").write_text(json.dumps(doc) + "\n", encoding="utf-8")
    old_result = EpisodeResult.from_json(doc)  # old results still load ...
    assert old_result.yes_step is None and not old_result.looks_recorded
    with pytest.raises(ValueError, match="run the bench again"):
        breakdown_report([old])
    # ... and, mixed with new ones, their misses are not given a cause.
    missed_before = replace(old_result, detected=False, reported=False, agent="b")
    assert "| b | falls | 1 | not recorded | – |" in breakdown_table([*rs, missed_before])
    assert "looks_recorded" not in found.to_json()


def test_the_world_records_when_the_verifier_first_saw_the_source_and_said_yes(
    home: tuple[Scene, GridMap],
) -> None:
    scene, grid = home
    ep = _good_view_start(scene, grid, demo_episode(positive=True))
    assert ep is not None
    w = SimWorld(scene, ep, grid=grid)
    assert w.looked_step is None and w.yes_step is None
    w.step("turn_left")  # the source is still in view: the first look is at step 1
    calls = [w.verify().emergency for _ in range(5)]
    assert w.looked_step == 1
    assert any(calls) and w.yes_step == 1


def _as(agent: str, eid: str, r: EpisodeResult) -> EpisodeResult:
    return replace(r, agent=agent, episode_id=eid)


def test_targets_table_gives_the_ratios_with_paired_intervals() -> None:
    results = []
    for cls in ("fall", "fire"):
        for i in range(40):
            eid, positive = f"{cls}-{i}", i % 2 == 0
            # ours reaches 32 of 40 (0.8), df 20 (0.5); ours misses 2 of 20 positives, df 10.
            results.append(
                _as("ours", eid, _result(cls, positive, i < 32, positive and i >= 4, 0.6))
            )
            results.append(
                _as("df", eid, _result(cls, positive, i < 20, positive and i >= 20, 0.4))
            )
            results.append(_as("oracle", eid, _result(cls, positive, True, positive, 1.0)))
    table = targets_table(results, n_boot=500)
    rows = {line.split(" | ")[0].lstrip("| "): line for line in table.splitlines()}
    sr = rows["falls AG SR ÷ df"].split(" | ")
    assert sr[1] == "0.800" and sr[2] == "df 0.500" and sr[3].startswith("1.60 [")
    lo, hi = (float(x) for x in sr[3][6:-1].split(", "))
    assert lo < 1.6 < hi and sr[5].strip(" |") == "yes"
    fnr = rows["fires EDFNR ÷ df"].split(" | ")
    assert fnr[3].startswith("0.20 [") and fnr[5].strip(" |") == "yes"
    spl = rows["falls AG SPL ÷ oracle SPL"].split(" | ")
    assert spl[3].startswith("0.60 [") and spl[5].strip(" |") == "no"
    assert "40 falls and 40 fires episodes" in table


def test_targets_table_names_a_missing_agent() -> None:
    only = [_as("ours", "e1", _result("fall", True, True, True))]
    with pytest.raises(ValueError, match="no results for agent 'df'"):
        targets_table(only)

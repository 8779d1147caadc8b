"""The human routine: activities by time of day, rooms, heatmaps and their noise."""

from __future__ import annotations

import numpy as np
import pytest

from sim_backend.routine import (
    ACTIVITIES,
    PROFILES,
    Household,
    noisy_heatmap,
    room_distribution,
)
from sim_backend.scene import Room, Scene, load_scene

EXAMPLE = "sim_backend/homes/example_home.json"


@pytest.fixture(scope="module")
def home() -> Scene:
    return load_scene(EXAMPLE)


def _square(rid: str, rtype: str, x: float) -> Room:
    return Room(rid, rtype, (((x, 0.0), (x + 3.0, 0.0), (x + 3.0, 3.0), (x, 3.0)),))


def test_office_worker_sleeps_at_night_and_is_away_at_noon() -> None:
    h = Household("office_worker", seed=1, jitter=0.2)
    for day in range(5):
        assert h.activity_at(3.0, day) == "sleeping"
        assert h.activity_at(12.0, day) == "away"
        assert h.activity_at(hour=23.9, day=day) in ("sleeping", "bathroom")


def test_schedules_vary_by_day_and_household() -> None:
    h = Household.sample(7, "retiree")
    assert h.schedule(0) != h.schedule(1)
    assert h.schedule(0) == h.schedule(0)  # a day is reproducible
    assert Household.sample(7) == Household.sample(7)
    profiles = {Household.sample(s).profile for s in range(40)}
    assert profiles == set(PROFILES)
    for day in range(20):
        starts = [t for t, _ in h.schedule(day)]
        assert starts[0] == 0.0 and starts == sorted(starts) and starts[-1] < 24.0
        assert all(a in ACTIVITIES for _, a in h.schedule(day))


def test_activities_resolve_to_rooms_with_fallbacks(home: Scene) -> None:
    assert room_distribution("cooking", home) == {"kitchen": 1.0}
    sleeping = room_distribution("sleeping", home)
    assert set(sleeping) == {"bedroom", "bedroom_2"}
    assert max(sleeping, key=sleeping.__getitem__) == "bedroom"  # the larger bedroom
    # The example home has no dining room: people eat in the kitchen.
    assert room_distribution("eating", home) == {"kitchen": 1.0}
    assert room_distribution("away", home) == {}
    small = Scene("s", (_square("k", "kitchen", 0.0), _square("b", "bedroom", 3.0)), (), ())
    assert room_distribution("working", small) == {"b": 1.0}
    assert room_distribution("watching_tv", small) == {"b": 1.0}  # TV in the bedroom
    with pytest.raises(ValueError, match="activity"):
        room_distribution("juggling", home)


def test_room_at_follows_the_activity(home: Scene) -> None:
    h = Household("office_worker", seed=2, jitter=0.1)
    rng = np.random.default_rng(0)
    assert {h.room_at(3.0, home, rng) for _ in range(20)} <= {"bedroom", "bedroom_2"}
    assert h.room_at(12.0, home, rng) is None  # at work


def test_heatmap_is_a_distribution_peaked_where_the_routine_is(home: Scene) -> None:
    h = Household("remote_worker", seed=3, jitter=0.2)
    night = h.heatmap(home, 3.0)
    assert set(night) == set(home.room_ids)
    assert sum(night.values()) == pytest.approx(1.0)
    assert night["bedroom"] > 0.6
    work = h.heatmap(home, 10.0)
    assert max(work, key=work.__getitem__) == "office"
    away = Household("office_worker", seed=4, jitter=0.1).heatmap(home, 12.5, window=0.5)
    assert away == pytest.approx({r: 1 / 7 for r in home.room_ids})  # nobody home: uniform
    with pytest.raises(ValueError, match="hour"):
        h.heatmap(home, 24.0)


def test_noisy_heatmap_adds_sigma_noise_and_renormalises() -> None:
    base = {"a": 0.7, "b": 0.2, "c": 0.1, "d": 0.0}
    rng = np.random.default_rng(5)
    noisy = noisy_heatmap(base, 0.05, rng)
    assert sum(noisy.values()) == pytest.approx(1.0)
    assert min(noisy.values()) > 0.0  # the floor keeps every room possible
    assert noisy != base
    expected = {"a": 0.7, "b": 0.2, "c": 0.1, "d": 0.001}
    assert noisy_heatmap(base, 0.0, rng) == pytest.approx(expected, rel=0.01)
    # The spread grows with sigma.
    diffs = {
        s: np.mean([abs(noisy_heatmap(base, s, rng)["b"] - 0.2) for _ in range(200)])
        for s in (0.05, 0.15)
    }
    assert diffs[0.05] < diffs[0.15]
    assert noisy_heatmap(base, 0.05, np.random.default_rng(9)) == noisy_heatmap(
        base, 0.05, np.random.default_rng(9)
    )
    with pytest.raises(ValueError, match="sigma"):
        noisy_heatmap(base, -1.0, rng)


def test_household_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="profile"):
        Household("astronaut", seed=0)
    with pytest.raises(ValueError, match="jitter"):
        Household("retiree", seed=0, jitter=5.0)

"""Search order: expected time to find the source, exact DP vs brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from world_model.search_order import (
    expected_time,
    expected_time_order,
    greedy_order,
    order_rooms,
)


def line_case() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # Robot at 0 on a line; room A at 1 m (p 0.4), room B at 10 m (p 0.6).
    probs = np.array([0.4, 0.6])
    from_robot = np.array([1.0, 10.0])
    between = np.array([[0.0, 9.0], [9.0, 0.0]])
    return probs, from_robot, between


def test_hand_case_where_greedy_is_worse() -> None:
    probs, c0, cb = line_case()
    assert greedy_order(probs) == [1, 0]
    # Greedy: B at 10, then A at 19 → 0.6·10 + 0.4·19 = 13.6.
    assert expected_time([1, 0], probs, c0, cb, 0.0) == pytest.approx(13.6)
    # A on the way: A at 1, B at 10 → 0.4·1 + 0.6·10 = 6.4.
    assert expected_time([0, 1], probs, c0, cb, 0.0) == pytest.approx(6.4)
    assert expected_time_order(probs, c0, cb, 0.0) == [0, 1]
    # With a 20 s scan per room the cheap detour no longer pays: B first is optimal.
    # B first: 0.6·30 + 0.4·59 = 41.6; A first: 0.4·21 + 0.6·50 = 38.4 → still A.
    assert expected_time([0, 1], probs, c0, cb, 20.0) == pytest.approx(38.4)
    assert expected_time_order(probs, c0, cb, 20.0) == [0, 1]
    # Per-room scan costs: a 60 s scan in A makes B first optimal.
    scans = np.array([60.0, 0.0])
    assert expected_time_order(probs, c0, cb, scans) == [1, 0]


def test_probabilities_are_normalised() -> None:
    probs, c0, cb = line_case()
    assert expected_time([0, 1], probs * 5, c0, cb, 0.0) == pytest.approx(6.4)


@pytest.mark.parametrize("seed", range(8))
def test_exact_dp_equals_brute_force_for_six_rooms(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 6
    pts = rng.uniform(0, 12, size=(n + 1, 2))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    probs = rng.dirichlet(np.ones(n) * 0.7)
    scans = rng.uniform(0, 4, size=n)
    c0, cb = d[0, 1:], d[1:, 1:]
    best = min(
        expected_time(list(p), probs, c0, cb, scans) for p in itertools.permutations(range(n))
    )
    order = expected_time_order(probs, c0, cb, scans)
    assert sorted(order) == list(range(n))
    assert expected_time(order, probs, c0, cb, scans) == pytest.approx(best)
    assert best <= expected_time(greedy_order(probs), probs, c0, cb, scans) + 1e-9


def test_rolling_horizon_beyond_exact_limit_beats_greedy() -> None:
    rng = np.random.default_rng(3)
    n = 16
    pts = rng.uniform(0, 20, size=(n + 1, 2))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    probs = rng.dirichlet(np.ones(n))
    c0, cb = d[0, 1:], d[1:, 1:]
    order = expected_time_order(probs, c0, cb, 2.0, exact_limit=8)
    assert sorted(order) == list(range(n))
    assert expected_time(order, probs, c0, cb, 2.0) < expected_time(
        greedy_order(probs), probs, c0, cb, 2.0
    )
    # With the limit above n the same call is exact and at least as good.
    small = expected_time_order(probs[:10], c0[:10], cb[:10, :10], 2.0, exact_limit=10)
    approx = expected_time_order(probs[:10], c0[:10], cb[:10, :10], 2.0, exact_limit=5)
    exact_t = expected_time(small, probs[:10], c0[:10], cb[:10, :10], 2.0)
    assert exact_t <= expected_time(approx, probs[:10], c0[:10], cb[:10, :10], 2.0) + 1e-9


def test_unreachable_room_goes_last_and_bad_input_is_refused() -> None:
    probs = np.array([0.3, 0.3, 0.4])
    c0 = np.array([2.0, 3.0, np.inf])
    cb = np.array([[0.0, 1.0, np.inf], [1.0, 0.0, np.inf], [np.inf, np.inf, 0.0]])
    assert expected_time_order(probs, c0, cb, 1.0)[-1] == 2
    with pytest.raises(ValueError, match="cost_between"):
        expected_time_order(probs, c0, cb[:2], 1.0)
    with pytest.raises(ValueError, match="order"):
        expected_time([0, 0, 1], probs, c0, cb, 1.0)
    assert expected_time_order(np.zeros(0), np.zeros(0), np.zeros((0, 0)), 1.0) == []


def test_order_rooms_skips_checked_rooms_and_keeps_global_indices() -> None:
    probs = np.array([0.1, 0.4, 0.2, 0.3])
    c0 = np.array([1.0, 10.0, 2.0, 3.0])
    cb = np.abs(c0[:, None] - c0[None, :])
    checked = np.array([True, False, False, False])
    assert order_rooms("greedy", probs, c0, cb, 0.0, checked) == [1, 3, 2]
    best = order_rooms("expected_time", probs, c0, cb, 0.0, checked)
    assert sorted(best) == [1, 2, 3]
    sub = [1, 2, 3]
    local = expected_time_order(probs[sub], c0[sub], cb[np.ix_(sub, sub)], 0.0)
    assert best == [sub[i] for i in local]
    with pytest.raises(ValueError, match="method"):
        order_rooms("random", probs, c0, cb, 0.0)  # type: ignore[arg-type]

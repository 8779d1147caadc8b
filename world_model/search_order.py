"""In which order to check rooms so that the source is found soonest.

The expected time to find the source is ``Σ_k P(room_k) · T_k`` where ``T_k`` is when
room k's scan is done. Written leg by leg it is ``Σ_k leg_k · (mass not yet checked
before leg k)``, and that remaining mass depends only on the *set* already visited,
so a Held–Karp dynamic programme over (visited set, last room) is exact. It runs in
O(2^n · n²) and is used up to ``exact_limit`` rooms (12 by default, a few ms);
beyond that a rolling horizon re-solves the DP on the most promising rooms and
commits to its first room, step by step.

Costs are times (or lengths at one speed: the order does not change). Paper mode
goes to the most probable room instead: :func:`greedy_order`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
# Unreachable legs cost this much instead of inf, so that inf × 0 mass stays 0.
_UNREACHABLE = 1e12


def greedy_order(probs: Array) -> list[int]:
    """Rooms by decreasing probability (ties by index): the paper's choice."""
    p = np.asarray(probs, dtype=np.float64)
    return [int(i) for i in np.argsort(-p, kind="stable")]


def expected_time(
    order: Sequence[int],
    probs: Array,
    cost_from_robot: Array,
    cost_between: Array,
    scan_cost: Array | float,
) -> float:
    """Σ P(r)·(time until r's scan is done) for visiting ``order``, probabilities normalised."""
    p, c0, cb, scan = _inputs(probs, cost_from_robot, cost_between, scan_cost)
    if sorted(order) != list(range(p.size)):
        raise ValueError(f"order: expected a permutation of 0..{p.size - 1}, got {list(order)}")
    total = float(p.sum())
    weights = p / total if total > 0 else np.full(p.size, 1.0 / p.size)
    t, out, last = 0.0, 0.0, -1
    for room in order:
        t += (c0[room] if last < 0 else cb[last, room]) + scan[room]
        out += float(weights[room]) * t
        last = room
    return out


def expected_time_order(
    probs: Array,
    cost_from_robot: Array,
    cost_between: Array,
    scan_cost: Array | float,
    exact_limit: int = 12,
) -> list[int]:
    """The visiting order minimising :func:`expected_time` (exact up to ``exact_limit`` rooms)."""
    p, c0, cb, scan = _inputs(probs, cost_from_robot, cost_between, scan_cost)
    n = p.size
    if n == 0:
        return []
    if not 1 <= exact_limit <= 16:
        raise ValueError(f"exact_limit: expected 1–16, got {exact_limit}")
    if n <= exact_limit:
        return _held_karp(p, c0, cb, scan)
    # Rolling horizon: exact DP on the rooms most worth visiting next, keep its first.
    order: list[int] = []
    remaining = list(range(n))
    here_costs = c0
    while remaining:
        rem = np.array(remaining)
        leg = here_costs[rem] + scan[rem]
        rate = p[rem] / np.maximum(leg, 1e-9)
        pick = rem[np.argsort(-rate, kind="stable")[:exact_limit]]
        sub = _held_karp(p[pick], here_costs[pick], cb[np.ix_(pick, pick)], scan[pick])
        nxt = int(pick[sub[0]])
        order.append(nxt)
        remaining.remove(nxt)
        here_costs = cb[nxt]
    return order


def order_rooms(
    method: Literal["greedy", "expected_time"],
    probs: Array,
    cost_from_robot: Array,
    cost_between: Array,
    scan_cost: Array | float,
    exclude: NDArray[np.bool_] | None = None,
) -> list[int]:
    """Rooms still to check (not in ``exclude``), in the order ``method`` picks.

    Indices refer to the full arrays, so the first entry is the room to go to next;
    re-plan whenever the posterior or the robot's position changes.
    """
    p, c0, cb, scan = _inputs(probs, cost_from_robot, cost_between, scan_cost)
    keep = np.arange(p.size) if exclude is None else np.flatnonzero(~np.asarray(exclude))
    if method == "greedy":
        return [int(keep[i]) for i in greedy_order(p[keep])]
    if method == "expected_time":
        sub = expected_time_order(p[keep], c0[keep], cb[np.ix_(keep, keep)], scan[keep])
        return [int(keep[i]) for i in sub]
    raise ValueError(f"method: expected 'greedy' or 'expected_time', got {method!r}")


def _inputs(
    probs: Array, cost_from_robot: Array, cost_between: Array, scan_cost: Array | float
) -> tuple[Array, Array, Array, Array]:
    p = np.asarray(probs, dtype=np.float64)
    n = p.size
    c0 = np.asarray(cost_from_robot, dtype=np.float64)
    cb = np.asarray(cost_between, dtype=np.float64)
    scan = np.broadcast_to(np.asarray(scan_cost, dtype=np.float64), (n,)).copy()
    if p.ndim != 1 or np.any(p < 0) or not np.all(np.isfinite(p)):
        raise ValueError("probs: expected a 1-D array of finite values ≥ 0")
    if c0.shape != (n,):
        raise ValueError(f"cost_from_robot: expected shape ({n},), got {c0.shape}")
    if cb.shape != (n, n):
        raise ValueError(f"cost_between: expected shape ({n}, {n}), got {cb.shape}")
    if np.any(np.isnan(c0)) or np.any(np.isnan(cb)) or np.any(np.isnan(scan)):
        raise ValueError("costs: nan is not a cost (use inf for unreachable)")
    return (
        p,
        np.minimum(c0, _UNREACHABLE),
        np.minimum(cb, _UNREACHABLE),
        np.minimum(scan, _UNREACHABLE),
    )


def _held_karp(p: Array, c0: Array, cb: Array, scan: Array) -> list[int]:
    """Exact DP over (visited set, last room); vectorised one set size at a time."""
    n = p.size
    full = (1 << n) - 1
    masks = np.arange(1 << n, dtype=np.int64)
    bits = (masks[:, None] >> np.arange(n)[None, :]) & 1
    # Mass not yet checked once the rooms in the set are done.
    remaining = float(p.sum()) - bits @ p
    popcount = bits.sum(axis=1)
    leg = cb + scan[None, :]  # leg[i, j]: move i → j and scan j
    best = np.full((1 << n, n), np.inf)
    parent = np.full((1 << n, n), -1, dtype=np.int64)
    singles = 1 << np.arange(n)
    best[singles, np.arange(n)] = (c0 + scan) * float(p.sum())
    for size in range(2, n + 1):
        sets = masks[popcount == size]
        for j in range(n):
            has_j = sets[(sets >> j) & 1 == 1]
            prev = has_j & ~(1 << j)
            vals = best[prev] + leg[:, j][None, :] * remaining[prev][:, None]
            arg = np.argmin(vals, axis=1)
            best[has_j, j] = vals[np.arange(has_j.size), arg]
            parent[has_j, j] = arg
    last = int(np.argmin(best[full]))
    order = [last]
    mask = full
    while parent[mask, last] >= 0:
        prev_last = int(parent[mask, last])
        mask &= ~(1 << last)
        last = prev_last
        order.append(last)
    order.reverse()
    return order

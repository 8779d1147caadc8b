"""The sequential confirmation test: decisions on scripted verdicts, and its moves."""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest

from sim_backend.world import SimSettings, VerifierModel
from world_model.confirmation import (
    ACCEPT,
    BLOCKED_NEAR_M,
    LOOK_AGAIN,
    REJECT,
    SEQUENTIAL,
    ConfirmationPolicy,
    VerifierRates,
)
from world_model.maps import GridMap

TARGET = (5.0, 5.0)


def _open_floor() -> GridMap:
    """A 10 m square room, walled round, nothing inside."""
    occupied = np.zeros((200, 200), dtype=bool)
    occupied[0, :] = occupied[-1, :] = occupied[:, 0] = occupied[:, -1] = True
    return GridMap((0.0, 0.0), 0.05, occupied, np.zeros((200, 200), dtype=np.int32), ("room",))


def test_the_test_s_parameters_are_the_harness_verifier_s_error_rates() -> None:
    model, sim = VerifierModel(), SimSettings()
    rates = VerifierRates()
    for f in fields(VerifierRates):
        if f.name in ("hfov_deg", "view_max_distance"):
            assert getattr(rates, f.name) == getattr(sim, f.name)
        else:
            assert getattr(rates, f.name) == getattr(model, f.name), f.name


def test_two_agreeing_views_from_independent_sides_confirm() -> None:
    p = SEQUENTIAL
    ev = p.start((3.0, 5.0), TARGET)  # seen from 2 m to the west
    assert p.decide(ev) == LOOK_AGAIN
    ev = p.update(ev, (5.0, 3.0), math.pi / 2, True)  # from the south: 90° round
    assert p.decide(ev) == ACCEPT
    # A posterior of a real emergency that the threshold asked for.
    assert ev.p_real >= 1 - p.alpha


def test_a_decoy_seen_from_one_side_only_is_not_confirmed() -> None:
    p = SEQUENTIAL
    ev = p.start((3.0, 5.0), TARGET)
    # A decoy repeats its "yes" to every view like the first: no evidence, however many.
    for k in range(p.max_looks - 1):
        assert p.decide(ev) == LOOK_AGAIN
        ev = p.update(ev, (3.2 + 0.1 * k, 5.1), 0.0, True)
    assert p.decide(ev) == REJECT
    # Nearer by more than a decoy's "same view" range is independent evidence.
    ev = p.update(p.start((1.0, 5.0), TARGET), (2.5, 5.0), 0.0, True)
    assert p.decide(ev) == ACCEPT


def test_good_view_noes_reject_and_one_miss_does_not_lose_it() -> None:
    p = SEQUENTIAL
    ev = p.start((3.0, 5.0), TARGET)
    ev = p.update(ev, (5.0, 3.0), math.pi / 2, False)  # facing it, 2 m: a "no"
    assert ev.p_real < 0.6 and p.decide(ev) == LOOK_AGAIN  # a real one is missed 4 %
    after_yes = p.update(ev, (7.0, 5.0), math.pi, True)
    assert p.decide(p.update(after_yes, (5.0, 7.0), -math.pi / 2, True)) == ACCEPT
    assert p.decide(p.update(ev, (7.0, 5.0), math.pi, False)) == REJECT


def test_a_no_with_the_detection_out_of_view_is_no_evidence() -> None:
    p = SEQUENTIAL
    ev = p.start((3.0, 5.0), TARGET)
    away = p.update(ev, (3.0, 5.0), math.pi, False)  # it looks the other way
    assert away.log_odds == ev.log_odds and p.decide(away) == LOOK_AGAIN


def test_the_next_look_approaches_the_detection_when_far() -> None:
    p, grid = SEQUENTIAL, _open_floor()
    robot = (1.0, 5.0, 0.0)  # 4 m west of it, facing it
    ev = p.start(robot[:2], TARGET)
    stand = p.next_view(ev, robot, grid, 0.25)
    assert stand is not None
    # Straight towards it (not along some other axis), nearer by more than 1 m.
    assert stand[1] == pytest.approx(5.0, abs=1e-6)
    assert 1.0 < math.dist(robot[:2], stand) < 2.0
    assert math.dist(stand, TARGET) < math.dist(robot[:2], TARGET) - p.rates.same_range_m
    assert p.facing(stand, TARGET) == pytest.approx(0.0)


def test_near_it_the_next_look_is_from_a_clearly_different_side_facing_it() -> None:
    p, grid = SEQUENTIAL, _open_floor()
    robot = (3.8, 5.0, 0.0)  # 1.2 m away: no room to get 1 m nearer
    ev = p.start(robot[:2], TARGET)
    stand = p.next_view(ev, robot, grid, 0.25)
    assert stand is not None
    turned = abs(math.atan2(stand[1] - 5.0, stand[0] - 5.0) - math.pi)
    assert min(turned, 2 * math.pi - turned) > p.rates.same_side_rad
    assert p.fresh(ev, stand) and p.rates.good_distance >= math.dist(stand, TARGET)
    heading = p.facing(stand, TARGET)
    assert p.in_view(ev, stand, heading)


def test_no_fresh_standpoint_means_no_next_view() -> None:
    p = SEQUENTIAL
    # A dead end 0.8 m wide and 1.5 m deep, the detection at its end: no other side,
    # no room to get nearer or farther by a metre.
    occupied = np.ones((200, 200), dtype=bool)
    occupied[96:112, 70:101] = False
    grid = GridMap((0.0, 0.0), 0.05, occupied, np.zeros((200, 200), dtype=np.int32), ("c",))
    ev = p.start((4.0, 5.2), (5.0, 5.2))
    assert p.next_view(ev, (4.0, 5.2, 0.0), grid, 0.25) is None


def test_a_standpoint_a_drive_could_not_reach_is_not_chosen_again() -> None:
    p, grid = SEQUENTIAL, _open_floor()
    ev = p.start((2.0, 5.0), (6.0, 5.0))
    robot = (2.0, 5.0, 0.0)
    first = p.next_view(ev, robot, grid, 0.25)
    assert first is not None
    again = p.next_view(replace(ev, blocked=(first,)), robot, grid, 0.25)
    # Another standpoint, still a good view of the detection, none near the one not reached.
    assert again is not None and math.dist(again, first) >= BLOCKED_NEAR_M
    assert math.dist(again, (6.0, 5.0)) <= p.rates.good_distance + 0.5


def test_the_count_mode_is_unchanged_and_modes_are_checked() -> None:
    assert ConfirmationPolicy().sequential  # the default, for the tree and every baseline
    p = ConfirmationPolicy(mode="count")
    assert p.mode == "count" and not p.sequential and p.views == 4
    assert p.confirmed(4) and not p.confirmed(3)
    with pytest.raises(ValueError, match="mode"):
        ConfirmationPolicy(mode="vote")

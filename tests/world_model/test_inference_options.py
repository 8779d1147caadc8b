"""Inference pieces on hand-computed cases, and the named option sets."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from world_model.inference_options import (
    PRESETS,
    DirectionObservation,
    InferenceOptions,
    direction_likelihood_step,
    direction_likelihood_von_mises,
    fuse_directions,
    lower_checked,
    negative_evidence,
    normalise,
    object_label_likelihood,
    paper_lower_checked,
    posterior,
    preset,
    triangulate,
)

NAN = float("nan")
DEG = math.pi / 180.0


def test_step_is_099_within_threshold_and_001_outside() -> None:
    bearings = np.array([0.0, 40 * DEG, 100 * DEG, NAN, 179 * DEG])
    got = direction_likelihood_step(bearings, observed=10 * DEG, threshold=45 * DEG)
    assert got.tolist() == [0.99, 0.99, 0.01, 0.99, 0.01]
    own_miss = direction_likelihood_step(bearings, 10 * DEG, 45 * DEG, own_room_hit=False)
    assert own_miss[3] == 0.01
    # Wrap-around: −170° and +175° are 15° apart.
    wrap = direction_likelihood_step(np.array([-170 * DEG]), 175 * DEG, 20 * DEG, hit=0.9, miss=0.2)
    assert wrap.tolist() == [0.9]


def test_step_posterior_matches_hand_computation() -> None:
    # Uniform prior over 3 rooms; the sound came from room 0's door.
    prior = np.full(3, 1 / 3)
    lik = direction_likelihood_step(np.array([0.0, math.pi, math.pi / 2]), 0.0, 30 * DEG)
    post = posterior(prior, lik)
    assert post == pytest.approx([0.99 / 1.01, 0.01 / 1.01, 0.01 / 1.01])
    assert post.sum() == pytest.approx(1.0)


def test_von_mises_is_soft_and_peaks_at_the_heard_direction() -> None:
    sigma = 30 * DEG
    got = direction_likelihood_von_mises(
        np.array([0.0, 30 * DEG, 180 * DEG, NAN]), 0.0, sigma, floor=0.01
    )
    assert got[0] == pytest.approx(1.0)
    expected_30 = 0.01 + 0.99 * math.exp((math.cos(sigma) - 1) / sigma**2)
    assert got[1] == pytest.approx(expected_30)
    assert got[1] == pytest.approx(0.01 + 0.99 * math.exp(-0.5), abs=0.02)  # ≈ Gaussian at 1σ
    assert got[2] == pytest.approx(0.01, abs=1e-3)
    assert got[3] == 1.0
    with pytest.raises(ValueError, match="sigma"):
        direction_likelihood_von_mises(np.zeros(2), 0.0, 0.0)


def test_fusing_two_positions_picks_the_room_both_point_at() -> None:
    # Rooms 0 and 1 both lie ahead from position A; only room 1 lies ahead from B.
    a = DirectionObservation((0.0, 0.0), 0.0, 20 * DEG, (0.0, 5 * DEG, math.pi))
    b = DirectionObservation((5.0, -5.0), math.pi / 2, 20 * DEG, (math.pi, math.pi / 2, math.pi))
    one = fuse_directions([a])
    both = fuse_directions([a, b])
    assert one[0] == pytest.approx(1.0) and one[1] > 0.9
    assert int(np.argmax(both)) == 1
    assert both[0] < 0.05
    with pytest.raises(ValueError, match="room_bearings"):
        fuse_directions([a, DirectionObservation((0, 0), 0.0, 0.3, (0.0,))])


def test_triangulate_crossing_and_parallel_rays() -> None:
    a = DirectionObservation((0.0, 0.0), 0.0, 0.1, ())
    b = DirectionObservation((4.0, -3.0), math.pi / 2, 0.1, ())
    assert triangulate([a, b]) == pytest.approx((4.0, 0.0))
    c = DirectionObservation((0.0, 1.0), 0.0, 0.1, ())
    assert triangulate([a, c]) is None
    assert triangulate([a]) is None


def test_object_label_likelihood_sums_traits_per_room() -> None:
    # Kitchen (0): stove 0.6 + toaster 0.3; living room (1): candle 0.3; bedroom (2): nothing.
    got = object_label_likelihood([0, 0, 1], [0.6, 0.3, 0.3], 3)
    assert got == pytest.approx([0.75, 0.25, 0.0])
    floored = object_label_likelihood([0, 0, 1], [0.6, 0.3, 0.3], 3, floor=0.1)
    assert floored == pytest.approx([1.0 / 1.5, 0.4 / 1.5, 0.1 / 1.5])


def test_paper_lowering_and_coverage_negative_evidence() -> None:
    prior = np.array([0.5, 0.3, 0.2])
    low = paper_lower_checked(prior, 0, factor=0.1)
    assert low == pytest.approx(np.array([0.05, 0.3, 0.2]) / 0.55)
    assert lower_checked is paper_lower_checked
    # A full scan with p_detect 0.9 leaves 10 % of the room's mass; half coverage 55 %.
    full = negative_evidence(prior, 0, coverage=1.0, p_detect=0.9)
    half = negative_evidence(prior, 0, coverage=0.5, p_detect=0.9)
    assert full == pytest.approx(np.array([0.05, 0.3, 0.2]) / 0.55)
    assert half == pytest.approx(np.array([0.275, 0.3, 0.2]) / 0.775)
    assert half[0] > full[0]
    with pytest.raises(ValueError, match="coverage"):
        negative_evidence(prior, 0, 1.5, 0.9)


def test_all_zero_falls_back_to_uniform_over_unchecked_rooms() -> None:
    prior = np.array([1.0, 0.0, 0.0, 0.0])
    checked = np.array([False, True, False, False])
    got = negative_evidence(prior, 0, coverage=1.0, p_detect=1.0, checked=checked)
    assert got == pytest.approx([0.0, 0.0, 0.5, 0.5])
    assert normalise(np.zeros(3)) == pytest.approx([1 / 3] * 3)
    everything = normalise(np.zeros(2), checked=np.array([True, True]))
    assert everything == pytest.approx([0.5, 0.5])
    assert paper_lower_checked(np.array([1.0, 0.0]), 0, 0.0) == pytest.approx([0.0, 1.0])


def test_presets_and_option_update() -> None:
    paper = preset("paper")
    assert (paper.direction, paper.label, paper.negative, paper.order) == (
        "step",
        "use",
        "fixed",
        "greedy",
    )
    assert not paper.fuse_directions
    assert preset("no-direction").direction == "none"
    assert preset("no-label").label == "none"
    assert preset("soft-direction").direction == "von_mises"
    assert preset("coverage").negative == "coverage"
    assert preset("expected-time").order == "expected_time"
    everything = preset("all")
    assert (everything.direction, everything.negative, everything.order) == (
        "von_mises",
        "coverage",
        "expected_time",
    )
    assert everything.fuse_directions
    assert set(PRESETS) >= {
        "paper",
        "no-direction",
        "no-label",
        "soft-direction",
        "coverage",
        "expected-time",
        "all",
        "default",
    }
    # What ships is the set that measured best on the benchmark (docs/benchmark.md):
    # everything, and a fire looked for near the objects that cause fires.
    assert preset("default") == replace(everything, object_views=True)
    assert preset("default").object_share == 0.5
    with pytest.raises(ValueError, match="expected one of .*paper"):
        preset("magic")

    prior = np.full(3, 1 / 3)
    label = np.array([0.2, 0.3, 0.5])
    bearings = np.array([0.0, math.pi, NAN])
    post = paper.update(prior, label, bearings, observed=0.0)
    expected = np.array([0.2 * 0.99, 0.3 * 0.01, 0.5 * 0.99])
    assert post == pytest.approx(expected / expected.sum())
    no_label = preset("no-label").update(prior, label, bearings, 0.0)
    assert no_label == pytest.approx(np.array([0.99, 0.01, 0.99]) / 1.99)
    assert preset("no-direction").update(prior, label, bearings, 0.0) == pytest.approx(label)
    assert paper.room_checked(np.array([0.5, 0.5, 0.0]), 0) == pytest.approx(
        [0.05 / 0.55, 0.5 / 0.55, 0.0]
    )


def test_options_validate_fields() -> None:
    with pytest.raises(ValueError, match="direction"):
        InferenceOptions(direction="loud")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="step_miss"):
        InferenceOptions(step_hit=0.2, step_miss=0.5)
    with pytest.raises(ValueError, match="lower_factor"):
        InferenceOptions(lower_factor=2.0)


def test_directions_likelihood_latest_only_or_fused() -> None:
    # From A the sound is ahead of rooms 0 and 1; from B only room 1 is consistent.
    a = DirectionObservation((0.0, 0.0), 0.0, 20 * DEG, (0.0, 10 * DEG, math.pi))
    b = DirectionObservation((5.0, -5.0), math.pi / 2, 20 * DEG, (math.pi, math.pi / 2, math.pi))
    paper = preset("paper")
    assert paper.directions_likelihood([a, b]).tolist() == [0.01, 0.99, 0.01]
    fused_step = InferenceOptions(fuse_directions=True).directions_likelihood([a, b])
    assert fused_step == pytest.approx(np.array([0.99 * 0.01, 0.99**2, 0.01**2]) / 0.99**2)
    fused_soft = preset("all").directions_likelihood([a, b])
    assert int(np.argmax(fused_soft)) == 1 and fused_soft[1] == pytest.approx(1.0)
    assert fused_soft == pytest.approx(fuse_directions([a, b], 0.01))
    with pytest.raises(ValueError, match="observations"):
        paper.directions_likelihood([])

"""Pieces of the source-room inference, and named sets of them.

Everything is a pure function over numpy arrays with rooms in one fixed order.
Likelihood functions return raw likelihoods (a 0.99/0.01 step stays 0.99/0.01);
functions that return a distribution return it normalised, and when every room
would get zero they fall back to uniform over the rooms not yet checked.

The paper's settings (step direction likelihood, label likelihood, a fixed
lowering factor for checked rooms, go to the most probable room) are preset
``"paper"``; every improvement is a named option measured against it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from interfaces.validation import excerpt

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]


# --- distributions ------------------------------------------------------------------


def normalise(p: NDArray[np.floating] | Sequence[float], checked: Mask | None = None) -> Array:
    """``p`` scaled to sum to one; all-zero (or non-finite) → uniform over unchecked rooms."""
    arr = np.asarray(p, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"p: expected a non-empty 1-D array, got shape {arr.shape}")
    arr = np.where(np.isfinite(arr) & (arr > 0), arr, 0.0)
    total = float(arr.sum())
    if total > 0:
        return np.asarray(arr / total)
    open_rooms = np.ones(arr.size, dtype=np.bool_) if checked is None else ~np.asarray(checked)
    if not open_rooms.any():
        open_rooms = np.ones(arr.size, dtype=np.bool_)
    return np.asarray(open_rooms / float(open_rooms.sum()))


def posterior(prior: Array, *likelihoods: Array, checked: Mask | None = None) -> Array:
    """P(r | a) ∝ P(r) · Π likelihoods, normalised."""
    out = np.asarray(prior, dtype=np.float64).copy()
    for lik in likelihoods:
        out = out * np.asarray(lik, dtype=np.float64)
    return normalise(out, checked)


# --- direction ----------------------------------------------------------------------


def angle_diff(a: NDArray[np.floating] | float, b: float) -> Array:
    """Absolute wrapped difference between angles (rad), in [0, π]; nan stays nan."""
    d = np.asarray(a, dtype=np.float64) - b
    return np.asarray(np.abs((d + math.pi) % (2.0 * math.pi) - math.pi))


def direction_likelihood_step(
    bearings: Array,
    observed: float,
    threshold: float,
    hit: float = 0.99,
    miss: float = 0.01,
    own_room_hit: bool = True,
) -> Array:
    """Paper P(a_dir | r): ``hit`` where the path's first-door bearing is within
    ``threshold`` (rad) of the heard direction, ``miss`` elsewhere.

    ``bearings`` is nan for the robot's own room (no door to leave through); a sound
    in the own room can come from any side, so it counts as a hit unless told not to.
    """
    b = np.asarray(bearings, dtype=np.float64)
    own = np.isnan(b)
    within = np.zeros(b.shape, dtype=np.bool_)
    within[~own] = angle_diff(b[~own], observed) <= threshold
    out = np.where(within, hit, miss)
    out[own] = hit if own_room_hit else miss
    return np.asarray(out, dtype=np.float64)


def direction_likelihood_von_mises(
    bearings: Array, observed: float, sigma: float, floor: float = 0.01, own_room_hit: bool = True
) -> Array:
    """Soft P(a_dir | r): floor + (1 − floor)·exp((cos Δ − 1) / σ²), peak 1 at Δ = 0.

    A bearing error of σ (rad) costs a factor ≈ e^-½, so nearby doors stay plausible
    when the direction estimate is noisy, where the step would drop them to 0.01.
    """
    if sigma <= 0:
        raise ValueError(f"sigma: expected > 0 rad, got {sigma}")
    b = np.asarray(bearings, dtype=np.float64)
    own = np.isnan(b)
    out = np.empty(b.shape, dtype=np.float64)
    d = angle_diff(b[~own], observed)
    out[~own] = floor + (1.0 - floor) * np.exp((np.cos(d) - 1.0) / (sigma * sigma))
    out[own] = 1.0 if own_room_hit else floor
    return out


@dataclass(frozen=True)
class DirectionObservation:
    """One heard direction: where the robot was, what it heard, and how sure it is.

    ``room_bearings`` are the first-door bearings (nan for the robot's own room)
    from that position, e.g. from ``PlacesGraph.paths_to_rooms``.
    """

    robot_xy: tuple[float, float]
    bearing: float
    sigma: float
    room_bearings: tuple[float, ...]


def fuse_directions(
    observations: Sequence[DirectionObservation], floor: float = 0.01, own_room_hit: bool = True
) -> Array:
    """Joint direction likelihood of repeated sounds heard from several positions.

    Independent errors: the product of per-observation von Mises likelihoods,
    computed in logs and rescaled to peak 1 so many observations cannot underflow.
    """
    if not observations:
        raise ValueError("observations: expected at least one direction observation")
    n = len(observations[0].room_bearings)
    log_l = np.zeros(n)
    for k, obs in enumerate(observations):
        if len(obs.room_bearings) != n:
            raise ValueError(
                f"observations[{k}].room_bearings: expected {n} rooms, got {len(obs.room_bearings)}"
            )
        lik = direction_likelihood_von_mises(
            np.array(obs.room_bearings), obs.bearing, obs.sigma, floor, own_room_hit
        )
        log_l += np.log(lik)
    return np.asarray(np.exp(log_l - log_l.max()))


def triangulate(observations: Sequence[DirectionObservation]) -> tuple[float, float] | None:
    """Least-squares point nearest every bearing ray; None when the rays are near-parallel.

    Each ray is weighted by 1/σ². Direction of arrival estimates point at the sound
    as heard (often a doorway), so use the point to rank rooms, not as ground truth.
    """
    a = np.zeros((2, 2))
    rhs = np.zeros(2)
    for obs in observations:
        u = np.array([math.cos(obs.bearing), math.sin(obs.bearing)])
        proj = np.eye(2) - np.outer(u, u)  # removes the along-ray component
        w = 1.0 / (obs.sigma * obs.sigma)
        a += w * proj
        rhs += w * proj @ np.asarray(obs.robot_xy, dtype=np.float64)
    if len(observations) < 2 or np.linalg.cond(a) > 1e6:
        return None
    x, y = np.linalg.solve(a, rhs)
    # A point behind every robot is not where the sound came from.
    ahead = [
        (x - o.robot_xy[0]) * math.cos(o.bearing) + (y - o.robot_xy[1]) * math.sin(o.bearing) > 0
        for o in observations
    ]
    return (float(x), float(y)) if any(ahead) else None


# --- label --------------------------------------------------------------------------


def object_label_likelihood(
    object_rooms: Sequence[int], object_traits: Sequence[float], n_rooms: int, floor: float = 0.0
) -> Array:
    """Paper P(a_l | r) for object-grounded labels: per-room sum of the trait, normalised.

    ``floor`` (added to every room before normalising) keeps rooms without a known
    cause possible; the paper uses 0.
    """
    if len(object_rooms) != len(object_traits):
        raise ValueError("object_traits: expected one value per entry of object_rooms")
    sums = np.full(n_rooms, float(floor))
    for room, value in zip(object_rooms, object_traits, strict=True):
        if not 0 <= room < n_rooms:
            raise ValueError(f"object_rooms: room index {room} outside 0..{n_rooms - 1}")
        sums[room] += float(value)
    return normalise(sums)


# --- negative evidence --------------------------------------------------------------


def paper_lower_checked(
    prior: Array, room: int, factor: float, checked: Mask | None = None
) -> Array:
    """Paper mode: a room checked without an emergency has its P(r) multiplied by ``factor``."""
    if not 0.0 <= factor <= 1.0:
        raise ValueError(f"factor: expected 0–1, got {factor}")
    out = np.asarray(prior, dtype=np.float64).copy()
    out[room] *= factor
    return normalise(out, _with(checked, room, out.size))


lower_checked = paper_lower_checked


def negative_evidence(
    prior: Array, room: int, coverage: float, p_detect: float, checked: Mask | None = None
) -> Array:
    """Bayes for a scan that found nothing: P'(r) ∝ P(r)·(1 − p_detect·coverage) in ``room``.

    ``coverage`` is the fraction of the room's free area the scan saw; a glance
    through a door (low coverage) lowers the room less than a full 360° scan.
    """
    if not 0.0 <= coverage <= 1.0:
        raise ValueError(f"coverage: expected 0–1, got {coverage}")
    if not 0.0 <= p_detect <= 1.0:
        raise ValueError(f"p_detect: expected 0–1, got {p_detect}")
    out = np.asarray(prior, dtype=np.float64).copy()
    out[room] *= 1.0 - p_detect * coverage
    return normalise(out, _with(checked, room, out.size))


def _with(checked: Mask | None, room: int, n: int) -> Mask:
    mask = (
        np.zeros(n, dtype=np.bool_)
        if checked is None
        else np.asarray(checked, dtype=np.bool_).copy()
    )
    mask[room] = True
    return mask


# --- option sets --------------------------------------------------------------------


@dataclass(frozen=True)
class InferenceOptions:
    """Which inference pieces run, and their knobs (angles in degrees)."""

    direction: Literal["step", "von_mises", "none"] = "step"
    label: Literal["use", "none"] = "use"
    negative: Literal["fixed", "coverage"] = "fixed"
    order: Literal["greedy", "expected_time", "expected_steps"] = "greedy"
    fuse_directions: bool = False
    step_threshold_deg: float = 45.0
    step_hit: float = 0.99
    step_miss: float = 0.01
    von_mises_sigma_deg: float = 30.0
    von_mises_floor: float = 0.01
    lower_factor: float = 0.1
    p_detect: float = 0.9
    # Coverage option: how far a scan sees the floor, when a room counts as searched,
    # and how many scans from different spots one room gets at most.
    view_range_m: float = 5.0
    close_coverage: float = 0.85
    max_views: int = 2
    # Coverage option: for an emergency that objects cause (a fire), a room's search
    # looks for those objects, weighted by how likely each is to cause it, and a scan
    # counts one as seen only this near (a good view of an appliance is within 3 m).
    object_views: bool = False
    object_range_m: float = 3.0
    # ... and how much of the room's search weight is on those objects; the rest is on
    # its floor, seen to view_range_m (an alarm sounding with no fire is anywhere).
    object_share: float = 0.5
    # Views (what each look saw, reported by the tree) as coverage: ``glimpses`` lowers
    # a room by what looks through its door saw, before it is searched; ``partial_scan``
    # turns only through the headings that show floor of the room not yet seen.
    glimpses: bool = False
    partial_scan: bool = False
    # The part of the camera's view a look counts as seen: the central 60° of the
    # simulator's 90° (at the frame's edges a source is cut off and missed).
    hfov_deg: float = 60.0
    # How far a single look counts as seeing the floor: the verifier is reliable only
    # near (its misses grow with distance), so less than a 360° scan's view_range_m.
    look_range_m: float = 3.0
    # A scan slice is worth its turns when it shows this share of the room's floor unseen.
    slice_min_gain: float = 0.03
    # expected_steps: the base's step (a turn of turn_deg, a forward step of forward_m).
    turn_deg: float = 15.0
    forward_m: float = 0.15

    def __post_init__(self) -> None:
        choices = {
            "direction": ("step", "von_mises", "none"),
            "label": ("use", "none"),
            "negative": ("fixed", "coverage"),
            "order": ("greedy", "expected_time", "expected_steps"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"{name}: expected one of {', '.join(allowed)}, got {getattr(self, name)!r}"
                )
        if not 0.0 < self.step_threshold_deg <= 180.0:
            raise ValueError(f"step_threshold_deg: expected 0–180, got {self.step_threshold_deg}")
        for name in (
            "step_hit",
            "step_miss",
            "von_mises_floor",
            "lower_factor",
            "p_detect",
            "close_coverage",
            "slice_min_gain",
            "object_share",
        ):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name}: expected 0–1, got {getattr(self, name)}")
        if self.step_miss > self.step_hit:
            raise ValueError(
                f"step_miss: expected ≤ step_hit ({self.step_hit}), got {self.step_miss}"
            )
        if not 0.0 < self.von_mises_sigma_deg <= 180.0:
            raise ValueError(f"von_mises_sigma_deg: expected 0–180, got {self.von_mises_sigma_deg}")
        if not self.look_range_m > 0.0:
            raise ValueError(f"look_range_m: expected > 0, got {self.look_range_m}")
        if not self.view_range_m > 0.0:
            raise ValueError(f"view_range_m: expected > 0, got {self.view_range_m}")
        if not self.object_range_m > 0.0:
            raise ValueError(f"object_range_m: expected > 0, got {self.object_range_m}")
        if self.max_views < 1:
            raise ValueError(f"max_views: expected at least 1, got {self.max_views}")
        if not 0.0 < self.hfov_deg <= 360.0:
            raise ValueError(f"hfov_deg: expected 0–360, got {self.hfov_deg}")
        if not 0.0 < self.turn_deg <= 180.0:
            raise ValueError(f"turn_deg: expected 0–180, got {self.turn_deg}")
        if not self.forward_m > 0.0:
            raise ValueError(f"forward_m: expected > 0, got {self.forward_m}")

    @property
    def tracks_views(self) -> bool:
        """Whether the looks' views count as coverage (glimpses or partial scans)."""
        return self.glimpses or self.partial_scan

    def direction_likelihood(
        self, bearings: Array, observed: float, sigma: float | None = None
    ) -> Array:
        """P(a_dir | r) per the selected model (all ones for ``"none"``).

        ``sigma`` is the estimate's own uncertainty (rad): an uncertain direction
        widens the step threshold to 2σ and the von Mises spread to σ, never
        narrows them below the configured values.
        """
        b = np.asarray(bearings, dtype=np.float64)
        if self.direction == "step":
            threshold = math.radians(self.step_threshold_deg)
            if sigma is not None:
                threshold = min(math.pi, max(threshold, 2.0 * sigma))
            return direction_likelihood_step(b, observed, threshold, self.step_hit, self.step_miss)
        if self.direction == "von_mises":
            spread = math.radians(self.von_mises_sigma_deg)
            if sigma is not None:
                spread = max(spread, sigma)
            return direction_likelihood_von_mises(b, observed, spread, self.von_mises_floor)
        return np.ones(b.shape)

    def directions_likelihood(self, observations: Sequence[DirectionObservation]) -> Array:
        """P(a_dir | r) for the directions heard during one event, latest last.

        With ``fuse_directions`` every observation counts (independent errors, so a
        product, rescaled to peak 1); without it only the latest does, as in the paper
        where new audio recomputes the likelihood.
        """
        if not observations:
            raise ValueError("observations: expected at least one direction observation")
        latest = observations[-1]
        if not self.fuse_directions or len(observations) == 1:
            return self.direction_likelihood(
                np.array(latest.room_bearings), latest.bearing, latest.sigma
            )
        if self.direction == "von_mises":
            return fuse_directions(observations, self.von_mises_floor)
        log_l = np.zeros(len(latest.room_bearings))
        for obs in observations:
            log_l += np.log(self.direction_likelihood(np.array(obs.room_bearings), obs.bearing))
        return np.asarray(np.exp(log_l - log_l.max()))

    def update(
        self,
        prior: Array,
        label_likelihood: Array,
        bearings: Array,
        observed: float | None,
        checked: Mask | None = None,
    ) -> Array:
        """One audio observation: P(r | a) ∝ P(r)·P(a_l | r)·P(a_dir | r), as configured."""
        lik_l = label_likelihood if self.label == "use" else np.ones(len(prior))
        lik_d = (
            self.direction_likelihood(bearings, observed)
            if observed is not None
            else np.ones(len(prior))
        )
        return posterior(prior, lik_l, lik_d, checked=checked)

    def room_checked(
        self, prior: Array, room: int, coverage: float = 1.0, checked: Mask | None = None
    ) -> Array:
        """Lower a room checked without an emergency, as configured."""
        if self.negative == "coverage":
            return negative_evidence(prior, room, coverage, self.p_detect, checked)
        return paper_lower_checked(prior, room, self.lower_factor, checked)


_PAPER = InferenceOptions()
PRESETS: dict[str, InferenceOptions] = {
    "paper": _PAPER,
    "no-direction": replace(_PAPER, direction="none"),
    "no-label": replace(_PAPER, label="none"),
    "soft-direction": replace(_PAPER, direction="von_mises"),
    "coverage": replace(_PAPER, negative="coverage"),
    "expected-time": replace(_PAPER, order="expected_time"),
    "all": replace(
        _PAPER,
        direction="von_mises",
        negative="coverage",
        order="expected_time",
        fuse_directions=True,
    ),
    # Search that spends steps where the emergency is likely (each alone, then together).
    "expected-steps": replace(_PAPER, order="expected_steps"),
    "partial-scan": replace(_PAPER, negative="coverage", partial_scan=True),
    "glimpses": replace(_PAPER, negative="coverage", glimpses=True),
}
PRESETS["object-views"] = replace(PRESETS["all"], object_views=True)
PRESETS["search"] = replace(
    PRESETS["all"], order="expected_steps", partial_scan=True, glimpses=True
)
# What ships: whichever measures best on the benchmark. On the 1152 episodes
# "all" missed the fewest emergencies of the research's pieces (EDFNR 0.24 / 0.41
# against the paper's 0.28 / 0.48) at equal AG SR; looking for a fire near the
# objects that cause fires then found more fires on both seeds (docs/benchmark.md).
PRESETS["default"] = PRESETS["object-views"]


def preset(name: str) -> InferenceOptions:
    """A named option set; unknown names list the valid ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(
            f"inference preset {excerpt(name)} is unknown; "
            f"expected one of {', '.join(sorted(PRESETS))}"
        ) from None

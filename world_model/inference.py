"""Which room did the sound come from? Bayesian inference over the P-DSG (paper §IV-C).

    P(r_i | a) ∝ P(r_i) · P(a_l | r_i) · P(a_dir | r_i)

``P(r_i)`` starts uniform and is lowered for every room checked without an
emergency; each new sound replaces ``P(a | r_i)`` (it is recomputed, not
multiplied in again). Labels of falls and calls for help are grounded in the
person (``P(a_l | r) ≈ P(Ag | r)``), fire alarms in objects (the summed
"likelihood of causing a fire" per room). The pieces and their named option
sets live in :mod:`world_model.inference_options`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from interfaces.messages import EmergencyClass
from world_model import search_order
from world_model.coverage import room_floor, seen_cells, view_blockers
from world_model.inference_options import (
    DirectionObservation,
    InferenceOptions,
    normalise,
    object_label_likelihood,
    paper_lower_checked,
)
from world_model.pdsg import SceneGraph
from world_model.places import PlacesGraph, RoomPath

# Emergency classes whose labels are grounded in the person, and in objects (by trait).
AGENT_GROUNDED = (EmergencyClass.FALL, EmergencyClass.DISTRESS)
OBJECT_GROUNDED = {EmergencyClass.FIRE: "fire"}


@dataclass
class AudioObservation:
    emergency_class: EmergencyClass
    robot_xy: tuple[float, float]
    direction: float | None
    sigma: float | None = None


@dataclass
class SourceInference:
    """The search state of one incident: prior, checked rooms, latest sound likelihood."""

    graph: SceneGraph
    places: PlacesGraph
    options: InferenceOptions
    scan_cost_m: float = 3.0
    room_ids: tuple[str, ...] = field(init=False)
    prior: NDArray[np.float64] = field(init=False)
    likelihood: NDArray[np.float64] = field(init=False)
    checked: NDArray[np.bool_] = field(init=False)
    unreachable: NDArray[np.bool_] = field(init=False)
    grounding: str = field(init=False, default="")
    observations: list[AudioObservation] = field(init=False, default_factory=list)
    directions: list[DirectionObservation] = field(init=False, default_factory=list)
    _blockers: NDArray[np.bool_] | None = field(init=False, default=None, repr=False)
    # Coverage option: floor seen per room, scans per room, and where to look next.
    _seen: dict[str, NDArray[np.bool_]] = field(init=False, default_factory=dict, repr=False)
    _views: dict[str, int] = field(init=False, default_factory=dict, repr=False)
    _coverage: dict[str, float] = field(init=False, default_factory=dict, repr=False)
    _next_view: dict[str, tuple[float, float]] = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.room_ids = self.graph.room_ids
        self.reset()

    def reset(self) -> None:
        n = len(self.room_ids)
        self.prior = np.full(n, 1.0 / n)
        self.likelihood = np.ones(n)
        self.checked = np.zeros(n, dtype=np.bool_)
        self.unreachable = np.zeros(n, dtype=np.bool_)
        self.observations = []
        self.directions = []
        self.grounding = ""
        self._seen, self._views, self._coverage, self._next_view = {}, {}, {}, {}

    # --- likelihoods ------------------------------------------------------------

    def label_likelihood(self, emergency_class: EmergencyClass) -> NDArray[np.float64]:
        n = len(self.room_ids)
        if emergency_class in OBJECT_GROUNDED:
            trait = OBJECT_GROUNDED[emergency_class]
            self.grounding = f"objects:{trait}"
            rooms = [
                self.room_ids.index(o.room) for o in self.graph.objects if o.room in self.room_ids
            ]
            values = [
                o.traits.get(trait, 0.0) for o in self.graph.objects if o.room in self.room_ids
            ]
            if sum(values) <= 0:
                return np.ones(n)
            return object_label_likelihood(rooms, values, n)
        self.grounding = "agent:person"
        probs = self.graph.person().room_probs
        return normalise([probs.get(r, 0.0) for r in self.room_ids])

    def bearings(self, paths: dict[str, RoomPath]) -> NDArray[np.float64]:
        """Initial bearing of the path to each room (nan: the robot's own room or unreachable)."""
        out = np.full(len(self.room_ids), np.nan)
        for i, r in enumerate(self.room_ids):
            p = paths.get(r)
            if p is not None and p.initial_bearing is not None:
                out[i] = p.initial_bearing
        return out

    # --- updates ----------------------------------------------------------------

    def observe_audio(self, obs: AudioObservation) -> NDArray[np.float64]:
        """A new sound: recompute P(a | r) and return the posterior."""
        paths = self.places.paths_to_rooms(*obs.robot_xy)
        lik_l = self.label_likelihood(obs.emergency_class)
        if self.options.label == "none":
            lik_l = np.ones(len(self.room_ids))
        lik_d: NDArray[np.float64] = np.ones(len(self.room_ids))
        if obs.direction is not None:
            sigma = (
                obs.sigma
                if obs.sigma is not None
                else math.radians(self.options.von_mises_sigma_deg)
            )
            self.directions.append(
                DirectionObservation(
                    obs.robot_xy, obs.direction, sigma, tuple(self.bearings(paths).tolist())
                )
            )
            if self.options.direction != "none":
                lik_d = self.options.directions_likelihood(self.directions)
        self.observations.append(obs)
        for i, r in enumerate(self.room_ids):
            if r not in paths:
                # No path: the sound cannot have come along one (nan would read as "own room").
                self.unreachable[i] = True
                lik_d[i] = min(lik_d[i], self.options.step_miss)
        self.likelihood = lik_l * lik_d
        return self.posterior()

    def room_checked(
        self, room: str, coverage: float = 1.0, seen_from: tuple[float, float] | None = None
    ) -> NDArray[np.float64]:
        """A room searched without finding the source.

        ``coverage``: the share of the full turn the scan completed. With the
        ``coverage`` option and ``seen_from`` (where the scan was made), the room
        is lowered by what the scans so far really saw of its floor, and stays open
        for a look from another spot until they saw enough (see :meth:`_cover`).
        """
        i = self.room_ids.index(room)
        if self.options.negative == "coverage" and seen_from is not None:
            return self._cover(i, coverage, seen_from)
        self.prior = self.options.room_checked(self.prior, i, coverage, self.checked)
        self.checked[i] = True
        return self.posterior()

    def _cover(self, i: int, sweep: float, xy: tuple[float, float]) -> NDArray[np.float64]:
        """Negative evidence from one more scan of room ``i``, and where to look next.

        P(missed | source in room) = 1 − p_detect · c, with ``c`` the share of the
        room's floor seen by all its scans: each scan scales the room by the ratio
        of that miss probability after and before it. The room closes once ``c``
        reaches ``close_coverage``, after ``max_views`` scans, or when no spot in
        it would show enough more; otherwise the next view is the spot that shows
        the most floor not yet seen.
        """
        o = self.options
        room = self.room_ids[i]
        grid = self.places.grid
        if self._blockers is None:
            self._blockers = view_blockers(grid, self.graph.objects)
        floor = room_floor(grid, room)
        n_floor = max(1, int(np.count_nonzero(floor)))
        before = self._seen.get(room, np.zeros(grid.shape, dtype=np.bool_))
        seen = before | (seen_cells(grid, xy, o.view_range_m, blockers=self._blockers) & floor)
        self._seen[room] = seen
        self._views[room] = self._views.get(room, 0) + 1
        c_old = self._coverage.get(room, 0.0)
        c_new = max(c_old, min(1.0, sweep * np.count_nonzero(seen) / n_floor))
        self._coverage[room] = c_new
        factor = (1.0 - o.p_detect * c_new) / (1.0 - o.p_detect * c_old)
        self.prior = paper_lower_checked(self.prior, i, min(1.0, factor), None)
        self._next_view.pop(room, None)
        if c_new < o.close_coverage and self._views[room] < o.max_views:
            spot = self._best_view(room, xy, floor & ~seen, n_floor)
            if spot is not None:
                self._next_view[room] = spot
                return self.posterior()
        self.checked[i] = True
        return self.posterior()

    def _best_view(
        self,
        room: str,
        xy: tuple[float, float],
        unseen: NDArray[np.bool_],
        n_floor: int,
        candidates: int = 16,
    ) -> tuple[float, float] | None:
        """The reachable place in ``room`` that shows the most unseen floor (None: too little)."""
        dist = self.places.distances_from(*xy)
        spots = [p for p in self.places.places if p.room == room and math.isfinite(dist[p.index])]
        if not spots:
            return None
        stride = max(1, len(spots) // candidates)
        best, gain = None, 0
        for p in spots[::stride]:
            g = int(
                np.count_nonzero(
                    seen_cells(
                        self.places.grid,
                        (p.x, p.y),
                        self.options.view_range_m,
                        blockers=self._blockers,
                    )
                    & unseen
                )
            )
            if g > gain:
                best, gain = (p.x, p.y), g
        # Another drive is worth it only for a real share of the room.
        return best if gain >= 0.1 * n_floor else None

    def room_unreachable(self, room: str) -> NDArray[np.float64]:
        self.unreachable[self.room_ids.index(room)] = True
        return self.posterior()

    def posterior(self) -> NDArray[np.float64]:
        return normalise(self.prior * self.likelihood, self.checked)

    # --- decisions ----------------------------------------------------------------

    def open_rooms(self) -> NDArray[np.bool_]:
        return ~(self.checked | self.unreachable)

    def next_room(self, robot_xy: tuple[float, float] | None) -> str | None:
        """The room to search next, or None when every reachable room is cleared."""
        open_mask = self.open_rooms()
        if not open_mask.any():
            return None
        post = self.posterior()
        idx = np.flatnonzero(open_mask)
        if robot_xy is None:
            return self.room_ids[int(idx[np.argmax(post[idx])])]
        if self.options.order == "expected_time" and idx.size > 1:
            ids = [self.room_ids[i] for i in idx]
            c0 = self.places.costs_from(robot_xy[0], robot_xy[1], ids)
            cb = self.places.travel_cost_matrix(ids)
            order = search_order.expected_time_order(post[idx], c0, cb, self.scan_cost_m)
            return ids[order[0]]
        # Ties (a uniform posterior) go to the nearest room rather than the first listed.
        costs = self.places.costs_from(robot_xy[0], robot_xy[1], [self.room_ids[i] for i in idx])
        best = max(range(idx.size), key=lambda k: (round(float(post[idx[k]]), 9), -float(costs[k])))
        return self.room_ids[int(idx[best])]

    def target_of(self, room: str, robot_xy: tuple[float, float]) -> tuple[float, float] | None:
        if room in self._next_view:
            return self._next_view[room]
        path = self.places.paths_to_rooms(*robot_xy).get(room)
        return path.waypoints[-1] if path is not None else None

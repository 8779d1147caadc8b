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
from world_model.coverage import (
    footprint,
    room_floor,
    seen_cells,
    seen_from,
    seen_in_view,
    view_blockers,
)
from world_model.inference_options import (
    DirectionObservation,
    InferenceOptions,
    normalise,
    object_label_likelihood,
    paper_lower_checked,
)
from world_model.maps import GridMap
from world_model.pdsg import ObjectNode, SceneGraph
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


@dataclass(frozen=True)
class _RoomObjects:
    """A room's objects that can cause the emergency, as object views search for them:
    each one's cells (flat indices of its footprint, one cell wider all round: the free
    cells in front of a tall one are what a look reaches) and its share of the room's
    trait weight (a look near the cooker counts for more than one near the table), and
    all their cells as a mask and as flat indices with the cells' centres (m)."""

    parts: tuple[NDArray[np.intp], ...]
    weights: tuple[float, ...]
    mask: NDArray[np.bool_]
    cells: NDArray[np.intp]
    x: NDArray[np.float64]
    y: NDArray[np.float64]

    @classmethod
    def of(
        cls, grid: GridMap, objects: list[ObjectNode], traits: list[float]
    ) -> _RoomObjects | None:
        index = np.arange(grid.occupied.size).reshape(grid.shape)
        kept = [
            (index[footprint(grid, o)].ravel(), w) for o, w in zip(objects, traits, strict=True)
        ]
        kept = [(part, w) for part, w in kept if part.size]
        if not kept:
            return None
        total = sum(w for _, w in kept)
        mask = np.zeros(grid.shape, dtype=np.bool_)
        for part, _ in kept:
            mask.ravel()[part] = True
        cells = np.flatnonzero(mask)
        rows, cols = np.unravel_index(cells, grid.shape)
        return cls(
            tuple(part for part, _ in kept),
            tuple(w / total for _, w in kept),
            mask,
            cells,
            grid.origin[0] + (cols + 0.5) * grid.resolution,
            grid.origin[1] + (rows + 0.5) * grid.resolution,
        )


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
    # Views reported by the looks (glimpses, scan slices), and cached step costs.
    _viewed: dict[str, int] = field(init=False, default_factory=dict, repr=False)
    _floors: dict[str, NDArray[np.bool_]] = field(init=False, default_factory=dict, repr=False)
    # Object views: each room's objects that can cause the emergency, per trait.
    _objects: dict[tuple[str, str], _RoomObjects | None] = field(
        init=False, default_factory=dict, repr=False
    )
    # Where a room's first object scan is made (None: nowhere worth it), per incident.
    _first_view: dict[str, tuple[float, float] | None] = field(
        init=False, default_factory=dict, repr=False
    )
    _between_turns: NDArray[np.float64] | None = field(init=False, default=None, repr=False)
    _scan_turns: dict[str, tuple[int, float]] = field(init=False, default_factory=dict, repr=False)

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
        self._viewed, self._scan_turns, self._first_view = {}, {}, {}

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
        floor = self._floor(room)
        n_floor = max(1e-9, self._mass(room, floor))
        before = self._seen.get(room, np.zeros(grid.shape, dtype=np.bool_))
        if o.tracks_views and self._viewed.get(room, 0) > 0:
            # The looks said what they saw (a partial scan turns less than 360°).
            seen, share = before, 1.0
        else:
            seen = before | (self._seen_at(room, xy) & floor)
            share = sweep
        self._seen[room] = seen
        self._views[room] = self._views.get(room, 0) + 1
        c_old = self._coverage.get(room, 0.0)
        c_new = max(c_old, min(1.0, share * self._mass(room, seen) / n_floor))
        self._credit(i, c_new)
        self._next_view.pop(room, None)
        if c_new < o.close_coverage and self._views[room] < o.max_views:
            spot = self._best_view(room, xy, self._unseen(room, floor, seen), n_floor)
            if spot is not None:
                self._next_view[room] = spot
                return self.posterior()
        self.checked[i] = True
        return self.posterior()

    def _blocks(self) -> NDArray[np.bool_]:
        if self._blockers is None:
            self._blockers = view_blockers(self.places.grid, self.graph.objects)
        return self._blockers

    def _room_objects(self, room: str) -> _RoomObjects | None:
        """What ``room``'s search looks for with ``object_views`` (an object-grounded
        class, a room with objects that can cause it); None: its floor, as without."""
        if not self.options.object_views or not self.grounding.startswith("objects:"):
            return None
        trait = self.grounding.removeprefix("objects:")
        key = (trait, room)
        if key not in self._objects:
            grid = self.places.grid
            mine = [
                o for o in self.graph.objects if o.room == room and o.traits.get(trait, 0.0) > 0
            ]
            self._objects[key] = _RoomObjects.of(grid, mine, [o.traits[trait] for o in mine])
        return self._objects[key]

    def _mass(self, room: str, cells: NDArray[np.bool_]) -> float:
        """How much of where the source can be in ``room`` the ``cells`` hold: their
        count, or with ``object_views`` their objects' share of the trait weight (and
        of the floor, by ``object_share``)."""
        found = self._room_objects(room)
        if found is None:
            return float(np.count_nonzero(cells))
        flat = cells.ravel()
        # An object counts as seen once a look reaches any of it.
        objects = float(
            sum(w for part, w in zip(found.parts, found.weights, strict=True) if flat[part].any())
        )
        share = self.options.object_share
        if share >= 1.0:
            return objects
        floor = self._bare_floor(room).ravel()
        seen = np.count_nonzero(flat & floor) / max(1, int(np.count_nonzero(floor)))
        return share * objects + (1.0 - share) * float(seen)

    def _unseen(
        self, room: str, cells: NDArray[np.bool_], seen: NDArray[np.bool_]
    ) -> NDArray[np.bool_]:
        """``cells`` not yet seen; an object a look reached is seen whole (the back of a
        cooker is never in line of sight, and no spot should be chosen for it)."""
        unseen = cells & ~seen
        found = self._room_objects(room)
        if found is not None:
            flat, done = unseen.ravel(), seen.ravel()
            for part in found.parts:
                if done[part].any():
                    flat[part] = False
        return unseen

    def _seen_at(self, room: str, xy: tuple[float, float]) -> NDArray[np.bool_]:
        """What a full turn at ``xy`` counts as seen of ``room``: the floor to
        ``view_range_m``; with ``object_views`` the objects only to ``object_range_m``."""
        grid = self.places.grid
        seen = seen_cells(grid, xy, self.options.view_range_m, blockers=self._blocks())
        found = self._room_objects(room)
        if found is not None:
            self._objects_within(room, found, xy, seen.ravel())
        return seen

    def _seen_from(self, room: str, spots: list[tuple[float, float]]) -> list[NDArray[np.bool_]]:
        """``_seen_at`` for the places graph's spots (their full turns remembered per map)."""
        views = seen_from(self.places.grid, spots, self.options.view_range_m, self._blocks())
        found = self._room_objects(room)
        if found is not None:
            for xy, view in zip(spots, views, strict=True):
                self._objects_within(room, found, xy, view)
        return views

    def _objects_within(
        self, room: str, found: _RoomObjects, xy: tuple[float, float], flat: NDArray[np.bool_]
    ) -> None:
        """Cut a full turn's flat mask (in place) to what the object search counts: the
        objects' cells within ``object_range_m`` of ``xy`` (the same rays, cut shorter),
        and the bare floor only with ``object_share`` below 1."""
        near = flat[found.cells] & (
            np.hypot(found.x - xy[0], found.y - xy[1]) <= self.options.object_range_m
        )
        if self.options.object_share < 1.0:
            flat &= self._bare_floor(room).ravel()
        else:
            flat[:] = False
        flat[found.cells] = near

    def _floor(self, room: str) -> NDArray[np.bool_]:
        """Where the source can be: the free floor, and with views also furniture (a fire
        is on the cooker, not the floor), which a look sees by its surface; with
        ``object_views``, the objects that cause it (and by ``object_share`` the floor)."""
        found = self._room_objects(room)
        if found is None:
            return self._bare_floor(room)
        if self.options.object_share >= 1.0:
            return found.mask
        return found.mask | self._bare_floor(room)

    def _bare_floor(self, room: str) -> NDArray[np.bool_]:
        if room not in self._floors:
            grid = self.places.grid
            self._floors[room] = (
                grid.room_mask(room) if self.options.tracks_views else room_floor(grid, room)
            )
        return self._floors[room]

    def _credit(self, i: int, c_new: float) -> None:
        """Lower room ``i`` to a miss probability of 1 − p_detect·c_new (from its last credit)."""
        room = self.room_ids[i]
        c_old = self._coverage.get(room, 0.0)
        if c_new <= c_old:
            return
        self._coverage[room] = c_new
        p = self.options.p_detect
        factor = (1.0 - p * c_new) / (1.0 - p * c_old)
        self.prior = paper_lower_checked(self.prior, i, min(1.0, factor), None)

    def view_seen(self, xy: tuple[float, float], yaw: float) -> NDArray[np.float64]:
        """One look (camera at ``xy`` facing ``yaw``) that found nothing.

        With ``glimpses`` or ``partial_scan`` the floor it had in view is remembered per
        room; with ``glimpses`` every room it saw into (through a door, too) is lowered
        at once by the share of its floor seen, so a room glimpsed empty on the way
        waits behind one not yet seen. Checked rooms stay as they are.
        """
        o = self.options
        if not o.tracks_views:
            return self.posterior()
        cone = seen_in_view(
            self.places.grid, xy, yaw, o.hfov_deg, o.look_range_m, blockers=self._blocks()
        )
        for i, room in enumerate(self.room_ids):
            floor = self._floor(room)
            new = cone & floor
            if not new.any():
                continue
            before = self._seen.get(room)
            seen = new if before is None else before | new
            self._seen[room] = seen
            self._viewed[room] = self._viewed.get(room, 0) + 1
            if o.glimpses and not self.checked[i]:
                n_floor = max(1, int(np.count_nonzero(floor)))
                self._credit(i, min(1.0, np.count_nonzero(seen) / n_floor))
        return self.posterior()

    def _slice_gains(
        self, room: str, xy: tuple[float, float], yaw: float, slices: int, slice_deg: float
    ) -> list[float]:
        """Share of ``room``'s floor not yet seen that each slice of a left turn would show."""
        o = self.options
        floor = self._floor(room)
        n_floor = max(1, int(np.count_nonzero(floor)))
        unseen = floor & ~self._seen.get(room, np.zeros_like(floor))
        gains = []
        for k in range(1, slices + 1):
            heading = yaw + math.radians(slice_deg * k)
            view = seen_in_view(
                self.places.grid, xy, heading, o.hfov_deg, o.look_range_m, self._blocks()
            )
            gain = np.count_nonzero(view & unseen) / n_floor
            gains.append(float(gain))
            unseen &= ~view
        return gains

    def scan_plan(
        self, room: str, xy: tuple[float, float], yaw: float, slice_deg: float = 45.0
    ) -> float:
        """How far (degrees, turning left in ``slice_deg`` slices, a look after each) the
        scan of ``room`` from here should turn: 360 without ``partial_scan``; with it, to
        the last slice that shows a real share of the floor not yet seen (0: none does)."""
        if not self.options.partial_scan or room not in self.room_ids:
            return 360.0
        if self._views.get(room, 0) > 0:
            # Back in a room already scanned (the sound still points there): look fully.
            return 360.0
        slices = max(1, math.ceil(360.0 / slice_deg - 1e-9))
        gains = self._slice_gains(room, xy, yaw, slices, slice_deg)
        worth = [k + 1 for k, g in enumerate(gains) if g >= self.options.slice_min_gain]
        return min(360.0, slice_deg * worth[-1]) if worth else 0.0

    def _best_view(
        self,
        room: str,
        xy: tuple[float, float],
        unseen: NDArray[np.bool_],
        n_floor: float,
        candidates: int = 16,
    ) -> tuple[float, float] | None:
        """The reachable place in ``room`` that shows the most unseen floor (None: too little)."""
        dist = self.places.distances_from(*xy)
        spots = [p for p in self.places.places if p.room == room and math.isfinite(dist[p.index])]
        if not spots:
            return None
        stride = max(1, len(spots) // candidates)
        best, gain = None, 0.0
        chosen = spots[::stride]
        flat = unseen.ravel()
        views = self._seen_from(room, [(p.x, p.y) for p in chosen])
        for p, seen in zip(chosen, views, strict=True):
            g = self._mass(room, flat & seen)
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

    def next_room(
        self, robot_xy: tuple[float, float] | None, robot_yaw: float | None = None
    ) -> str | None:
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
        if self.options.order == "expected_steps" and idx.size > 1:
            c0, cb, scan = self.step_costs(robot_xy, [int(i) for i in idx], robot_yaw)
            order = search_order.expected_time_order(post[idx], c0, cb, scan)
            return self.room_ids[int(idx[order[0]])]
        # Ties (a uniform posterior) go to the nearest room rather than the first listed.
        costs = self.places.costs_from(robot_xy[0], robot_xy[1], [self.room_ids[i] for i in idx])
        best = max(range(idx.size), key=lambda k: (round(float(post[idx[k]]), 9), -float(costs[k])))
        return self.room_ids[int(idx[best])]

    def step_costs(
        self, robot_xy: tuple[float, float], rooms: list[int], robot_yaw: float | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Base steps to reach each room (forward steps and turns), between rooms, and to
        scan each (its turns): what ``expected_steps`` orders the rooms by.

        A drive costs its length in forward steps plus a turn step per ``turn_deg`` of
        heading change along the path; a scan a full turn, or with ``partial_scan``
        only the slices that would show floor not yet seen from the room's viewpoint.
        """
        o = self.options
        ids = [self.room_ids[i] for i in rooms]
        paths = self.places.paths_to_rooms(*robot_xy)
        c0 = np.full(len(rooms), np.inf)
        for k, r in enumerate(ids):
            p = paths.get(r)
            if p is not None:
                c0[k] = p.length / o.forward_m + _turns(p.waypoints, robot_yaw, o.turn_deg)
        lengths = self.places.travel_cost_matrix(ids)
        turns = self._turns_between()[np.ix_(rooms, rooms)]
        cb = lengths / o.forward_m + turns
        full = 360.0 / o.turn_deg
        scan = np.full(len(rooms), full)
        if o.partial_scan:
            for k, r in enumerate(ids):
                scan[k] = self._scan_steps(r, full)
        return c0, cb, scan

    def _turns_between(self) -> NDArray[np.float64]:
        """Turn steps along the path between every two rooms' viewpoints (fixed: cached)."""
        if self._between_turns is None:
            n = len(self.room_ids)
            out = np.zeros((n, n))
            for i, r in enumerate(self.room_ids):
                vp = self.places.viewpoints.get(r)
                if vp is None:
                    continue
                place = self.places.places[vp]
                paths = self.places.paths_to_rooms(place.x, place.y)
                for j, q in enumerate(self.room_ids):
                    if q in paths and j != i:
                        out[i, j] = _turns(paths[q].waypoints, None, self.options.turn_deg)
            self._between_turns = out
        return self._between_turns

    def _scan_steps(self, room: str, full: float) -> float:
        """Turn steps a partial scan from the room's viewpoint would take (cached per view)."""
        seen = self._seen.get(room)
        key = 0 if seen is None else int(np.count_nonzero(seen))
        cached = self._scan_turns.get(room)
        if cached is not None and cached[0] == key:
            return cached[1]
        vp = self.places.viewpoints.get(room)
        if vp is None or key == 0:
            steps = full
        else:
            place = self.places.places[vp]
            # Arrival heading unknown: the slices of a whole turn that show floor unseen.
            gains = self._slice_gains(room, (place.x, place.y), 0.0, 8, 45.0)
            worth = sum(1 for g in gains if g >= self.options.slice_min_gain)
            steps = full * worth / 8.0
        self._scan_turns[room] = (key, steps)
        return steps

    def target_of(self, room: str, robot_xy: tuple[float, float]) -> tuple[float, float] | None:
        if room in self._next_view:
            return self._next_view[room]
        found = self._room_objects(room)
        if found is not None and not self._views.get(room):
            # The first scan, too, from where the objects that cause it are near.
            if room not in self._first_view:
                cells = found.mask
                seen = self._seen.get(room)
                if seen is not None:
                    cells = self._unseen(room, cells, seen)
                mass = max(1e-9, self._mass(room, cells))
                self._first_view[room] = self._best_view(room, robot_xy, cells, mass)
            spot = self._first_view[room]
            if spot is not None:
                self._next_view[room] = spot
                return spot
        path = self.places.paths_to_rooms(*robot_xy).get(room)
        return path.waypoints[-1] if path is not None else None


def _turns(waypoints: list[tuple[float, float]], start_yaw: float | None, turn_deg: float) -> float:
    """Turn steps to follow ``waypoints`` (from ``start_yaw`` when known)."""
    total, heading = 0.0, start_yaw
    for (x0, y0), (x1, y1) in zip(waypoints, waypoints[1:], strict=False):
        if math.hypot(x1 - x0, y1 - y0) < 1e-6:
            continue
        h = math.atan2(y1 - y0, x1 - x0)
        if heading is not None:
            total += abs((h - heading + math.pi) % (2.0 * math.pi) - math.pi)
        heading = h
    return math.degrees(total) / turn_deg

"""A person's daily routine: where they are, hour by hour.

The research placed the fallen person with HOMER, a generator of household
activity schedules: pick a time, take the activity then, map it to a room. This
module plays that part. A :class:`Household` follows one of a few profiles
(retiree, remote worker, office worker, night shift); each household's wake
time and habits vary with its seed, and each day's schedule is re-sampled with
jitter. Activities map to room types, resolved against a concrete scene (a home
without a dining room eats in the kitchen).

The agent is given a room-level heatmap at the episode's hour
(:meth:`Household.heatmap`) with Gaussian noise added (:func:`noisy_heatmap`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sim_backend.scene import Scene

ACTIVITIES = (
    "sleeping",
    "bathroom",
    "dressing",
    "cooking",
    "eating",
    "watching_tv",
    "working",
    "reading",
    "cleaning",
    "away",
)

# Room types where each activity happens, with weights; types a home lacks are
# dropped and the rest renormalised. "away" happens in no room.
ACTIVITY_ROOMS: dict[str, tuple[tuple[str, float], ...]] = {
    "sleeping": (("bedroom", 1.0),),
    "bathroom": (("bathroom", 1.0),),
    "dressing": (("bedroom", 0.8), ("bathroom", 0.2)),
    "cooking": (("kitchen", 1.0),),
    "eating": (("dining_room", 0.75), ("kitchen", 0.25)),
    "watching_tv": (("living_room", 1.0),),
    "working": (("office", 1.0),),
    "reading": (("living_room", 0.6), ("bedroom", 0.25), ("office", 0.15)),
    "cleaning": (
        ("kitchen", 0.3),
        ("living_room", 0.25),
        ("bathroom", 0.2),
        ("hallway", 0.1),
        ("bedroom", 0.15),
    ),
    "away": (),
}
# Where an activity goes when the home has none of its room types.
FALLBACK_ROOMS: dict[str, tuple[str, ...]] = {
    "eating": ("living_room",),
    "working": ("living_room", "bedroom", "dining_room"),
    "reading": ("living_room",),
    "dressing": ("bedroom",),
}
_LAST_RESORT = ("living_room", "bedroom", "kitchen")

# Daily templates: (start hour, activity), in order, covering the whole day.
PROFILES: dict[str, tuple[tuple[float, str], ...]] = {
    "retiree": (
        (0.0, "sleeping"),
        (7.0, "bathroom"),
        (7.4, "cooking"),
        (7.9, "eating"),
        (8.5, "reading"),
        (10.0, "cleaning"),
        (11.0, "away"),
        (12.0, "cooking"),
        (12.6, "eating"),
        (13.3, "watching_tv"),
        (15.5, "reading"),
        (17.5, "cooking"),
        (18.3, "eating"),
        (19.0, "watching_tv"),
        (21.5, "bathroom"),
        (22.0, "sleeping"),
    ),
    "remote_worker": (
        (0.0, "sleeping"),
        (7.0, "bathroom"),
        (7.4, "dressing"),
        (7.6, "cooking"),
        (8.0, "eating"),
        (8.5, "working"),
        (12.3, "cooking"),
        (12.7, "eating"),
        (13.2, "working"),
        (17.5, "away"),
        (18.5, "cooking"),
        (19.2, "eating"),
        (19.8, "watching_tv"),
        (22.0, "reading"),
        (23.0, "bathroom"),
        (23.3, "sleeping"),
    ),
    "office_worker": (
        (0.0, "sleeping"),
        (6.5, "bathroom"),
        (6.9, "dressing"),
        (7.1, "cooking"),
        (7.4, "eating"),
        (7.8, "away"),
        (17.8, "cleaning"),
        (18.3, "cooking"),
        (19.0, "eating"),
        (19.6, "watching_tv"),
        (21.8, "reading"),
        (22.6, "bathroom"),
        (23.0, "sleeping"),
    ),
    "night_shift": (
        (0.0, "away"),
        (7.5, "cooking"),
        (8.0, "eating"),
        (8.5, "bathroom"),
        (9.0, "sleeping"),
        (16.0, "bathroom"),
        (16.4, "dressing"),
        (16.6, "cooking"),
        (17.1, "eating"),
        (17.7, "watching_tv"),
        (19.5, "cleaning"),
        (20.3, "reading"),
        (21.3, "cooking"),
        (21.8, "eating"),
        (22.3, "away"),
    ),
}


@dataclass(frozen=True)
class Household:
    """One person's habits: a profile, shifted and varied by ``seed``.

    ``wake_shift`` moves the whole template (hours); ``jitter`` is the standard
    deviation (hours) of each activity's start on a given day; ``tv_vs_reading``
    is the chance that an evening of TV becomes reading (and back).
    """

    profile: str
    seed: int
    wake_shift: float = 0.0
    jitter: float = 0.25
    tv_vs_reading: float = 0.2

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            known = ", ".join(PROFILES)
            raise ValueError(f"profile: expected one of {known}, got {self.profile!r}")
        if not 0.0 <= self.jitter <= 2.0:
            raise ValueError(f"jitter: expected 0–2 hours, got {self.jitter}")
        if not -3.0 <= self.wake_shift <= 3.0:
            raise ValueError(f"wake_shift: expected -3 to 3 hours, got {self.wake_shift}")
        if not 0.0 <= self.tv_vs_reading <= 1.0:
            raise ValueError(f"tv_vs_reading: expected a probability, got {self.tv_vs_reading}")

    @classmethod
    def sample(cls, seed: int, profile: str | None = None) -> Household:
        """A household drawn from ``seed`` (its profile too, unless given)."""
        rng = np.random.default_rng(seed)
        names = sorted(PROFILES)
        chosen = profile if profile is not None else names[int(rng.integers(len(names)))]
        return cls(
            profile=chosen,
            seed=seed,
            wake_shift=round(float(rng.uniform(-1.0, 1.0)), 2),
            jitter=round(float(rng.uniform(0.15, 0.4)), 2),
            tv_vs_reading=round(float(rng.uniform(0.05, 0.4)), 2),
        )

    def schedule(self, day: int = 0) -> tuple[tuple[float, str], ...]:
        """Day ``day``'s schedule: (start hour, activity) sorted, starting at 0."""
        return _schedule(self, day)

    def activity_at(self, hour: float, day: int = 0) -> str:
        """What the person is doing at ``hour`` on day ``day``."""
        _check_hour(hour)
        current = "sleeping"
        for start, activity in self.schedule(day):
            if start > hour:
                break
            current = activity
        return current

    def room_at(self, hour: float, scene: Scene, rng: np.random.Generator) -> str | None:
        """The room the person is in at ``hour`` on a random day; None when away."""
        day = int(rng.integers(1_000_000))
        dist = room_distribution(self.activity_at(hour, day), scene)
        if not dist:
            return None
        rooms = list(dist)
        return rooms[int(rng.choice(len(rooms), p=list(dist.values())))]

    def heatmap(
        self, scene: Scene, hour: float, days: int = 60, window: float = 1.0
    ) -> dict[str, float]:
        """P(person in room) around ``hour``: averaged over ``days`` sampled days,
        at times spread over ``hour ± window``; time away from home is left out.
        A home-less hour (always away) gives a uniform map."""
        _check_hour(hour)
        acc = dict.fromkeys(scene.room_ids, 0.0)
        times = np.linspace(hour - window, hour + window, 9)
        where: dict[str, dict[str, float]] = {}
        for day in range(days):
            for t in times:
                activity = self.activity_at(float(t) % 24.0, day)
                if activity not in where:
                    where[activity] = room_distribution(activity, scene)
                for rid, p in where[activity].items():
                    acc[rid] += p
        total = sum(acc.values())
        if total <= 0.0:
            return {rid: 1.0 / len(acc) for rid in acc}
        return {rid: v / total for rid, v in acc.items()}


def room_distribution(activity: str, scene: Scene) -> dict[str, float]:
    """Where ``activity`` happens in ``scene``: room id -> probability (empty if away).

    Within a type, the largest room (the main bedroom, the main bathroom) takes
    75 % and the others share the rest.
    """
    if activity not in ACTIVITY_ROOMS:
        raise ValueError(f"activity: expected one of {', '.join(ACTIVITIES)}, got {activity!r}")
    if activity == "away":
        return {}
    by_type: dict[str, list[str]] = {}
    for room in sorted(scene.rooms, key=lambda r: -r.area()):
        by_type.setdefault(room.type, []).append(room.id)
    weights = [(t, w) for t, w in ACTIVITY_ROOMS[activity] if t in by_type]
    if not weights:
        fallback = FALLBACK_ROOMS.get(activity, ()) + _LAST_RESORT
        present = [t for t in fallback if t in by_type]
        weights = [(present[0], 1.0)] if present else []
    if not weights:
        return {rid: 1.0 / len(scene.rooms) for rid in scene.room_ids}
    total = sum(w for _, w in weights)
    out: dict[str, float] = {}
    for t, w in weights:
        ids = by_type[t]
        shares = [1.0] if len(ids) == 1 else [0.75] + [0.25 / (len(ids) - 1)] * (len(ids) - 1)
        for rid, share in zip(ids, shares, strict=True):
            out[rid] = out.get(rid, 0.0) + w / total * share
    return out


def noisy_heatmap(
    heatmap: Mapping[str, float],
    sigma: float = 0.05,
    rng: np.random.Generator | None = None,
    floor: float = 1e-3,
) -> dict[str, float]:
    """``heatmap`` with Gaussian noise of std ``sigma`` added per room, clipped at
    ``floor`` (no room becomes impossible) and renormalised to sum to one."""
    if sigma < 0 or not math.isfinite(sigma):
        raise ValueError(f"sigma: expected a finite value >= 0, got {sigma}")
    if not heatmap:
        raise ValueError("heatmap: expected at least one room")
    rng = rng if rng is not None else np.random.default_rng()
    keys = list(heatmap)
    values = np.array([float(heatmap[k]) for k in keys]) + rng.normal(0.0, sigma, len(keys))
    values = np.maximum(values, floor)
    values /= values.sum()
    return {k: float(v) for k, v in zip(keys, values, strict=True)}


def _check_hour(hour: float) -> None:
    if not (math.isfinite(hour) and 0.0 <= hour < 24.0):
        raise ValueError(f"hour: expected 0 <= hour < 24, got {hour}")


@functools.lru_cache(maxsize=4096)
def _schedule(household: Household, day: int) -> tuple[tuple[float, str], ...]:
    # A day's schedule depends only on the household and the day number.
    rng = np.random.default_rng([household.seed, day, 0x5EED])
    template = PROFILES[household.profile]
    out: list[tuple[float, str]] = []
    for i, (start, activity) in enumerate(template):
        if i == 0:
            t = 0.0
        else:
            t = start + household.wake_shift + float(rng.normal(0.0, household.jitter))
            t = min(max(t, out[-1][0] + 0.05), 23.95)
        if activity in ("watching_tv", "reading") and rng.random() < household.tv_vs_reading:
            activity = "reading" if activity == "watching_tv" else "watching_tv"
        out.append((t, activity))
    # A short bathroom visit or two while at home and awake.
    for _ in range(int(rng.integers(0, 3))):
        t = float(rng.uniform(0.0, 24.0))
        current = next((a for s, a in reversed(out) if s <= t), out[0][1])
        if current in ("away", "sleeping", "bathroom"):
            continue
        resume = next((s for s, _ in out if s > t), 24.0)
        end = min(t + float(rng.uniform(0.1, 0.25)), resume)
        out.append((t, "bathroom"))
        if end < resume:
            out.append((end, current))
        out.sort()
    return tuple(sorted(out))

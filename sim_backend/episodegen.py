"""The HomeEmergency episode generator (the research paper, §III).

Episodes split evenly between falls and fires and between positives and
negatives, and each cell evenly over the homes (1152 over 36 homes: 288 a cell,
32 a home). Falls place the fallen person in the room of the activity their
routine gives at a random hour; fall negatives drop a box or suitcase anywhere.
Fires burn at an object that can catch fire; fire negatives sound an alarm with
no fire. Alarms are periodic, aperiodic or semi-periodic in equal thirds.
Each home has one household; households cycle through the routine profiles.
An episode is kept only if some reachable pose has a good view of its source (the
view that success requires); otherwise it is drawn again from a derived seed, so no
episode is one that no agent could succeed at. Every episode draws from its own
seed, derived from the run's seed and its id, so the same arguments always give
byte-identical files.

CLI (mounted under ``home-emergency``)::

    generate scenes   --count 36   --seed S --out DIR [--pictures]
    generate episodes --scenes DIR --count 1152 --seed S --out FILE
                      [--sigma 0.05] [--periodic-falls]

Scene paths in an episode file are relative to the file's directory.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.ndimage as ndi
from numpy.typing import NDArray

from interfaces.messages import EmergencyClass
from sim_backend.episode import AudioSpec, Episode, Source, save_episodes
from sim_backend.homegen import derive_seed, generate_homes
from sim_backend.raster import rasterize
from sim_backend.routine import PROFILES, Household, noisy_heatmap, room_distribution
from sim_backend.scene import FIRE_SOURCES, Scene, SceneError, load_scene
from world_model.maps import GridMap

DISTRACTOR_SOUNDS = ("door_slam", "dishes", "tv", "speech")
CELLS = (
    (EmergencyClass.FALL, True),
    (EmergencyClass.FALL, False),
    (EmergencyClass.FIRE, True),
    (EmergencyClass.FIRE, False),
)
# Episode ids name the research's sets (falls, fires); an id seeds its episode, so these
# names stay what they were when the benchmark's episodes were first generated.
_ID_SET = {EmergencyClass.FALL: "falls", EmergencyClass.FIRE: "fires"}


@dataclass(frozen=True)
class EpisodeSettings:
    """Knobs of the protocol; the defaults are the benchmark's."""

    step_budget: int = 500
    resolution: float = 0.05  # m a cell of the map used for placing things
    robot_radius: float = 0.25
    start_clearance: float = 0.3  # m from the robot's start to any obstacle
    source_clearance: float = 0.2  # m from a person, box or alarm to any obstacle
    min_start_distance: float = 1.5  # m between the robot's start and the source
    distractor_p: float = 0.15
    fall_by_furniture_p: float = 0.7  # a fallen person lies within 0.6 m of an obstacle
    low_freq_alarm_p: float = 0.25  # share of alarms that are 520 Hz rather than T3

    def __post_init__(self) -> None:
        if self.step_budget < 1:
            raise ValueError(f"step_budget: expected at least 1, got {self.step_budget}")
        if not 0.01 <= self.resolution <= 0.5:
            raise ValueError(f"resolution: expected 0.01–0.5 m, got {self.resolution}")
        for name in ("robot_radius", "start_clearance", "source_clearance", "min_start_distance"):
            value = getattr(self, name)
            if not 0.0 <= value <= 5.0:
                raise ValueError(f"{name}: expected 0–5 m, got {value}")
        for name in ("distractor_p", "low_freq_alarm_p", "fall_by_furniture_p"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name}: expected a probability in [0, 1], got {value}")


# Negative sources: (sound, footprint, height).
_FALL_NEGATIVES = {
    "box": ("box_fall", (0.5, 0.4), 0.4),
    "suitcase": ("suitcase_fall", (0.45, 0.7), 0.7),
}
# A portable alarm unit on the floor (what the camera must find for a fire negative).
_ALARM_SIZE = ((0.35, 0.35), 0.35)
# Draws of an episode before giving up on finding a source some pose views well.
_VIEW_ATTEMPTS = 50


class _Home:
    """One scene with what sampling needs: its map, free cells and household."""

    def __init__(
        self, path: str, scene: Scene, household: Household, settings: EpisodeSettings
    ) -> None:
        self.path = path
        self.settings = settings
        self.scene = scene
        self.household = household
        self.grid: GridMap = rasterize(scene, settings.resolution)
        clearance = self.grid.clearance()
        # The robot's reachable region: the largest connected free area for its disc.
        free = self.grid.free_for(settings.robot_radius)
        labels, n = ndi.label(free, structure=np.ones((3, 3), dtype=bool))
        if n == 0:
            radius = settings.robot_radius
            raise ValueError(f"{path}: no free space for a robot of radius {radius} m")
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        self.reachable = labels == int(np.argmax(sizes))
        # Cells well inside one room (not in a doorway), so the room of a spot is unambiguous.
        rooms = self.grid.room_index
        k = 2 * math.ceil(0.15 / settings.resolution) + 1
        inside = (rooms >= 0) & (
            ndi.maximum_filter(rooms, size=k) == ndi.minimum_filter(rooms, size=k)
        )
        roomy = clearance > settings.start_clearance
        self.start_cells = np.argwhere(self.reachable & roomy & inside)
        self.source_cells = np.argwhere((clearance > settings.source_clearance) & inside)
        self.fire_objects = [o for o in scene.objects if o.category in FIRE_SOURCES]
        if self.start_cells.size == 0 or self.source_cells.size == 0:
            raise ValueError(f"{path}: no free floor to place the robot or a source")
        self._view_grid: GridMap | None = None

    def viewable(self, episode: Episode) -> bool:
        """Whether a pose reachable from the start sees the source as success requires,
        judged with the simulator's own map, camera and thresholds. The nearest such
        pose is stored in the episode's ``meta`` for the measures to reuse."""
        from sim_backend import camera
        from sim_backend.metrics import VIEW_META, view_record
        from sim_backend.world import SimSettings

        sim = SimSettings()
        if self._view_grid is None:
            # The placement map already is the simulator's map at the default resolution.
            same = math.isclose(self.settings.resolution, sim.map_resolution)
            self._view_grid = self.grid if same else rasterize(self.scene, sim.map_resolution)
        cam = camera.CameraModel(
            width=sim.image_width, height=sim.image_height, hfov_deg=sim.hfov_deg
        )
        record = view_record(
            self.scene,
            self._view_grid,
            episode,
            sim.robot_radius,
            cam,
            sim.success_min_fraction,
            sim.success_max_distance,
            sim.turn_deg,
        )
        if record is None:
            return False
        episode.meta[VIEW_META] = record
        return True

    def spot(self, cells: NDArray[np.int64], rng: np.random.Generator) -> tuple[float, float]:
        row, col = cells[int(rng.integers(len(cells)))]
        x, y = self.grid.to_world((int(row), int(col)))
        return (round(x, 3), round(y, 3))

    def body_fits(self, x: float, y: float, yaw: float, length: float, room: str) -> bool:
        """A lying body along ``yaw``: every point of its axis clear of furniture, in ``room``."""
        clearance = self.grid.clearance()
        for t in np.linspace(-length / 2, length / 2, 9):
            px, py = x + math.cos(yaw) * t, y + math.sin(yaw) * t
            cell = self.grid.to_cell(px, py)
            if not self.grid.in_bounds(cell) or clearance[cell] <= self.settings.source_clearance:
                return False
            if self.grid.room_at(px, py) != room:
                return False
        return True


def split_counts(count: int) -> list[int]:
    """Episodes per cell (falls+, falls−, fires+, fires−), as even as possible."""
    return [count // 4 + (1 if i < count % 4 else 0) for i in range(4)]


def generate_episodes(
    scenes: Sequence[tuple[str, Scene]],
    count: int,
    seed: int,
    sigma: float = 0.05,
    periodic_falls: bool = False,
    progress: bool = False,
    settings: EpisodeSettings | None = None,
) -> list[Episode]:
    """``count`` episodes over ``scenes`` ((path as written in the episode, scene) pairs)."""
    if count < 1:
        raise ValueError(f"count: expected at least 1 episode, got {count}")
    if not scenes:
        raise ValueError("scenes: expected at least one scene")
    if sigma < 0 or not math.isfinite(sigma):
        raise ValueError(f"sigma: expected a finite value >= 0, got {sigma}")
    settings = settings if settings is not None else EpisodeSettings()
    # Households cycle through the profiles in scene order, so every kind of day is
    # equally represented; each household's own habits still vary with its seed.
    profiles = sorted(PROFILES)
    first = derive_seed(seed, "profiles") % len(profiles)
    homes = [
        _Home(
            path,
            scene,
            Household.sample(
                derive_seed(seed, "household", scene.name), profiles[(first + i) % len(profiles)]
            ),
            settings,
        )
        for i, (path, scene) in enumerate(scenes)
    ]
    plan: list[tuple[int, int, int, int]] = []  # cell, home, index in (home, cell), pattern
    for c, n in enumerate(split_counts(count)):
        per_home = [0] * len(homes)
        # Alarm patterns in exact thirds, shuffled so no home gets only one kind.
        patterns = np.random.default_rng(derive_seed(seed, "patterns", c)).permutation(
            [i % 3 for i in range(n)]
        )
        for j in range(n):
            h = j % len(homes)
            plan.append((c, h, per_home[h], int(patterns[j])))
            per_home[h] += 1
    plan.sort(key=lambda p: (p[1], p[0], p[2]))
    from tqdm import tqdm

    out = []
    for c, h, k, pattern in tqdm(plan, desc="episodes", unit="ep", disable=not progress):
        eclass, positive = CELLS[c]
        home = homes[h]
        eid = f"{home.scene.name}-{_ID_SET[eclass]}-{'pos' if positive else 'neg'}-{k:04d}"
        base_seed = derive_seed(seed, "episode", eid)
        for attempt in range(_VIEW_ATTEMPTS):
            # The first draw keeps the id's own seed, so viewable episodes are unchanged.
            ep_seed = base_seed if attempt == 0 else derive_seed(base_seed, "redraw", attempt)
            ep = _episode(home, eid, ep_seed, eclass, positive, pattern, sigma, periodic_falls)
            if home.viewable(ep):
                break
        else:
            raise ValueError(
                f"{home.path}: no {eclass.value} episode with a good view of its source "
                f"in {_VIEW_ATTEMPTS} draws"
            )
        out.append(ep)
    return out


def _episode(
    home: _Home,
    eid: str,
    ep_seed: int,
    eclass: EmergencyClass,
    positive: bool,
    pattern_index: int,
    sigma: float,
    periodic_falls: bool,
) -> Episode:
    rng = np.random.default_rng(ep_seed)
    scene = home.scene
    cfg = home.settings
    meta: dict[str, object] = {"household": home.household.profile}
    minute = int(rng.integers(24 * 60))
    if eclass == EmergencyClass.FALL and positive:
        source, minute, activity = _fallen_person(home, rng, minute)
        meta["activity"] = activity
        audio = (
            AudioSpec("help_call", "periodic", period_steps=int(rng.integers(25, 46)))
            if periodic_falls
            else AudioSpec("person_fall", "aperiodic")
        )
    elif eclass == EmergencyClass.FALL:
        kind = "box" if rng.random() < 0.5 else "suitcase"
        sound, size, height = _FALL_NEGATIVES[kind]
        x, y = home.spot(home.source_cells, rng)
        room = home.grid.room_at(x, y) or scene.room_ids[0]
        source = Source(kind, room, (x, y), size, height, _yaw15(rng))
        audio = AudioSpec(sound, "aperiodic")
    else:
        if positive:
            if not home.fire_objects:
                kinds = ", ".join(FIRE_SOURCES)
                raise ValueError(f"{home.path}: no object that can catch fire ({kinds})")
            obj = home.fire_objects[int(rng.integers(len(home.fire_objects)))]
            # Flames and smoke: a little wider than the object and rising above it.
            size = (round(obj.size[0] + 0.2, 3), round(obj.size[1] + 0.2, 3))
            source = Source(
                "fire", obj.room, obj.position, size, round(obj.height + 0.3, 3), obj.yaw, obj.id
            )
        else:
            x, y = home.spot(home.source_cells, rng)
            room = home.grid.room_at(x, y) or scene.room_ids[0]
            source = Source("alarm", room, (x, y), _ALARM_SIZE[0], _ALARM_SIZE[1], 0.0)
        sound = "low_freq_alarm_520" if rng.random() < cfg.low_freq_alarm_p else "smoke_alarm_t3"
        audio, mode = _alarm(home, rng, sound, pattern_index, source.position)
        if mode:
            meta["semi_periodic"] = mode
    hour = minute / 60.0
    heat = noisy_heatmap(home.household.heatmap(scene, hour), sigma, rng)
    start = _start(home, rng, source.position)
    distractors: tuple[str, ...] = ()
    if rng.random() < cfg.distractor_p:
        n = int(rng.integers(1, 3))
        picks = rng.choice(len(DISTRACTOR_SOUNDS), size=n, replace=False)
        distractors = tuple(DISTRACTOR_SOUNDS[int(i)] for i in sorted(picks))
    return Episode(
        id=eid,
        scene=home.path,
        seed=ep_seed,
        start=start,
        hour=hour,
        heatmap={k: round(v, 6) for k, v in heat.items()},
        emergency_class=eclass,
        positive=positive,
        source=source,
        audio=audio,
        step_budget=cfg.step_budget,
        distractors=distractors,
        meta=meta,
    )


def _fallen_person(home: _Home, rng: np.random.Generator, minute: int) -> tuple[Source, int, str]:
    """The person where their routine puts them at a time they are at home."""
    for _ in range(200):
        hour = minute / 60.0
        activity = home.household.activity_at(hour, int(rng.integers(1_000_000)))
        room = None
        if activity != "away":
            dist = room_distribution(activity, home.scene)
            rooms = list(dist)
            room = rooms[int(rng.choice(len(rooms), p=list(dist.values())))]
        if room is not None:
            mask = home.grid.room_mask(room)
            cells = home.source_cells[mask[home.source_cells[:, 0], home.source_cells[:, 1]]]
            if rng.random() < home.settings.fall_by_furniture_p:
                # Most falls happen beside something (a bed, a bath, a sofa, a wall).
                near = home.grid.clearance()[cells[:, 0], cells[:, 1]] <= 0.6
                if near.any():
                    cells = cells[near]
            for _ in range(100):
                if len(cells) == 0:
                    break
                x, y = home.spot(cells, rng)
                yaw = round(float(rng.uniform(0.0, math.pi)), 3)
                if home.body_fits(x, y, yaw, 1.7, room):
                    return Source("person", room, (x, y), (1.7, 0.5), 0.3, yaw), minute, activity
        minute = int(rng.integers(24 * 60))
    raise ValueError(f"{home.path}: found no free floor for a fallen person")


def _alarm(
    home: _Home,
    rng: np.random.Generator,
    sound: str,
    pattern_index: int,
    source: tuple[float, float],
) -> tuple[AudioSpec, str]:
    pattern = ("periodic", "aperiodic", "semi_periodic")[pattern_index]
    period = int(rng.integers(20, 41))
    if pattern == "periodic":
        return AudioSpec(sound, "periodic", period_steps=period), ""
    if pattern == "aperiodic":
        return AudioSpec(sound, "aperiodic"), ""
    if rng.random() < 0.5:
        return AudioSpec(
            sound, "semi_periodic", period_steps=period, stop_step=int(rng.integers(60, 201))
        ), "stops"
    # Further alarms elsewhere make later directions worthless.
    src_room = home.grid.room_at(*source)
    extras = []
    for _ in range(int(rng.integers(1, 3))):
        for _ in range(50):
            x, y = home.spot(home.source_cells, rng)
            if home.grid.room_at(x, y) != src_room:
                extras.append((x, y))
                break
    return AudioSpec(
        sound,
        "semi_periodic",
        period_steps=period,
        extra_positions=tuple(extras),
        extra_from_step=int(rng.integers(40, 151)),
    ), "extra_alarms"


def _start(
    home: _Home, rng: np.random.Generator, source: tuple[float, float]
) -> tuple[float, float, float]:
    """A random reachable spot anywhere in the home, away from the source, facing a 15° step."""
    x, y = home.spot(home.start_cells, rng)
    for _ in range(200):
        if math.hypot(x - source[0], y - source[1]) >= home.settings.min_start_distance:
            break
        x, y = home.spot(home.start_cells, rng)
    return (x, y, _yaw15(rng))


def _yaw15(rng: np.random.Generator) -> float:
    return round(math.radians(15 * int(rng.integers(24))), 6)


# --- command line -----------------------------------------------------------------


def add_generate_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``generate scenes`` and ``generate episodes`` to a CLI's subparsers."""
    gen = subparsers.add_parser("generate", help="generate procedural homes or benchmark episodes")
    sub = gen.add_subparsers(dest="generate_what", required=True)
    sc = sub.add_parser("scenes", help="write procedural homes (home_XXX.json)")
    sc.add_argument("--count", type=int, default=36, help="number of homes (default 36)")
    sc.add_argument("--seed", type=int, default=0)
    sc.add_argument("--out", type=Path, required=True, help="output directory")
    sc.add_argument("--pictures", action="store_true", help="also write home_XXX.png")
    sc.add_argument(
        "--stats",
        action="store_true",
        help="also print a table of each home's room graph, size and sweep cost",
    )
    ep = sub.add_parser("episodes", help="write benchmark episodes (JSON Lines)")
    ep.add_argument("--scenes", type=Path, required=True, help="directory of scene .json files")
    ep.add_argument("--count", type=int, default=1152, help="number of episodes (default 1152)")
    ep.add_argument("--seed", type=int, default=0)
    ep.add_argument("--out", type=Path, required=True, help="output .jsonl file")
    ep.add_argument("--sigma", type=float, default=0.05, help="heatmap noise std (default 0.05)")
    ep.add_argument(
        "--periodic-falls",
        action="store_true",
        help="falls call for help periodically (the ablation)",
    )
    gen.set_defaults(func=run_generate)


def run_generate(args: argparse.Namespace) -> int:
    """Run a parsed ``generate`` command; 0 on success, 2 on a user error."""
    t0 = time.perf_counter()
    try:
        if args.generate_what == "scenes":
            if args.count < 1:
                raise ValueError(f"--count: expected at least 1, got {args.count}")
            paths = generate_homes(args.count, args.seed, args.out, pictures=args.pictures)
            print(f"wrote {len(paths)} homes to {args.out} in {time.perf_counter() - t0:.1f} s")
            if args.stats:
                from sim_backend.homegen import stats_table

                print(stats_table([load_scene(p) for p in paths]))
            return 0
        if args.count < 1:
            raise ValueError(f"--count: expected at least 1, got {args.count}")
        if args.sigma < 0:
            raise ValueError(f"--sigma: expected a value >= 0, got {args.sigma}")
        if not args.scenes.is_dir():
            raise ValueError(f"--scenes: {args.scenes} is not a directory")
        files = sorted(args.scenes.glob("*.json"))
        if not files:
            raise ValueError(f"--scenes: no scene files (*.json) in {args.scenes}")
        base = Path(args.out).resolve().parent
        scenes = [
            (Path(os.path.relpath(f.resolve(), base)).as_posix(), load_scene(f)) for f in files
        ]
        episodes = generate_episodes(
            scenes, args.count, args.seed, args.sigma, args.periodic_falls, progress=True
        )
        save_episodes(episodes, args.out)
        print(
            f"wrote {len(episodes)} episodes over {len(scenes)} scenes to {args.out} "
            f"in {time.perf_counter() - t0:.1f} s"
        )
        return 0
    except (ValueError, SceneError, OSError) as exc:
        print(f"home-emergency: error: {exc}", file=sys.stderr)
        return 2


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="home-emergency")
    add_generate_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return run_generate(args)


if __name__ == "__main__":
    raise SystemExit(main())

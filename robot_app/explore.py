"""``home-emergency explore``: build the P-DSG by driving the simulated robot through a home.

On a robot this is how the home becomes known: describe it as a scene file (rooms,
doors, furniture) and explore it here; the P-DSG and the map (``map.json``) land
in the state directory, where the robot composition starts from them.

The simulator runs the scene with no emergency (a silent episode whose source is
far outside the home), the skills and the ``explore`` skill start on one
embedded Zenoh session, and the explore goal is sent over Zenoh like any other
skill goal. The graph is saved atomically (``<state_dir>/pdsg.json`` by default,
the previous good copy kept as ``.bak``), a summary is printed and a picture
of the home with the objects found is written.

:func:`cached_graph` explores each home once and reuses the graph, keyed by the
scene file's content (and the settings that shape the graph): the benchmark's way in.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import math
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from interfaces.action import ActionClient, GoalHandle
from interfaces.backend import ZenohBackend
from interfaces.files import atomic_write_bytes
from interfaces.messages import (
    EXPLORE,
    BackendInfo,
    EmergencyClass,
    ExploreFeedback,
    ExploreGoal,
    ExploreResult,
    SkillResult,
)
from robot_app.config import AppConfig, ConfigError, state_dir
from robot_app.launch import new_stack, start_backend, start_skills
from sim_backend.episode import AudioSpec, Episode, Source
from sim_backend.raster import rasterize
from sim_backend.scene import Scene, load_scene
from sim_backend.world import SimSettings
from skills.explore import ExploreSettings
from world_model.home_map import save_home_map
from world_model.pdsg import GraphFileError, SceneGraph
from world_model.traits import TraitProvider


class ExploreError(RuntimeError):
    """Exploration did not finish (the skill failed, timed out or went away)."""


def example_scene_path() -> Path:
    return Path(__file__).resolve().parent.parent / "sim_backend" / "homes" / "example_home.json"


def explore_settings(cfg: AppConfig) -> ExploreSettings:
    """The ``explore`` config section as :class:`ExploreSettings`."""
    return cfg.explore


def sim_settings(cfg: AppConfig) -> SimSettings:
    return SimSettings(robot_radius=cfg.robot.radius, map_resolution=cfg.robot.map_resolution)


def exploration_episode(scene: Scene, sim: SimSettings | None = None) -> Episode:
    """A quiet episode for exploring: nothing happens, the budget is practically unlimited.

    The robot starts at the most open spot of the home (its dock, in a real home).
    The episode's source (every episode has one) lies far outside the home, so the
    camera never sees it and no sound is ever played."""
    sim = sim or SimSettings()
    grid = rasterize(scene, sim.map_resolution)
    clearance = np.where(grid.room_index >= 0, grid.clearance(), 0.0)
    cell = np.unravel_index(int(np.argmax(clearance)), clearance.shape)
    x, y = grid.to_world((int(cell[0]), int(cell[1])))
    _, _, x1, y1 = scene.bounds()
    source = Source("box", scene.rooms[0].id, (x1 + 1000.0, y1 + 1000.0), (0.1, 0.1), 0.1)
    return Episode(
        id=f"explore-{scene.name}",
        scene=scene.name,
        seed=0,
        start=(x, y, 0.0),
        hour=12.0,
        heatmap={r.id: 1.0 / len(scene.rooms) for r in scene.rooms},
        emergency_class=EmergencyClass.FALL,
        positive=False,
        source=source,
        audio=AudioSpec(sound="box_fall", level_db=-200.0),
        step_budget=1_000_000,
    )


@dataclass
class Exploration:
    """What one exploration produced."""

    graph: SceneGraph
    result: ExploreResult
    wall_s: float
    # The maps and heatmap the robot was given (kept as ``map.json`` next to the P-DSG).
    info: BackendInfo | None = None


def run_exploration(
    scene: Scene,
    cfg: AppConfig,
    graph_path: str | Path | None = None,
    settings: ExploreSettings | None = None,
    traits: TraitProvider | None = None,
    progress: bool = False,
) -> Exploration:
    """Explore ``scene`` in the simulator, every component on one embedded Zenoh session."""
    settings = settings or explore_settings(cfg)
    sim = sim_settings(cfg)
    t0 = time.perf_counter()
    stack = new_stack()
    try:
        start_backend(stack, scene, exploration_episode(scene, sim), sim)
        info = ZenohBackend(stack.session, stack.keys).info()
        # start_skills serves "explore" with the shared planner and follower.
        start_skills(
            stack, cfg, explore_graph_path=graph_path, explore_settings=settings, traits=traits
        )
        wake = threading.Event()
        client = ActionClient(stack.session, stack.keys, EXPLORE, wake=wake)
        stack.parts.append(client)
        if not client.wait_for_server(5.0):
            raise ExploreError("the explore skill did not come up within 5 s")
        handle = client.send(ExploreGoal(return_graph=True), settings.timeout_s)
        result = _wait(client, handle, wake, progress)
    finally:
        stack.close()
    if result.status != "succeeded" or result.data is None or result.data.graph is None:
        raise ExploreError(f"exploration {result.status}: {result.code} {result.message}".strip())
    graph = SceneGraph.from_json(result.data.graph, "explore result")
    return Exploration(graph, result.data, time.perf_counter() - t0, info)


def _wait(
    client: ActionClient[ExploreGoal, ExploreResult],
    handle: GoalHandle[ExploreGoal, ExploreResult],
    wake: threading.Event,
    progress: bool,
) -> SkillResult[ExploreResult]:
    """Poll the goal to its end, showing rooms visited and objects found: a bar on a
    terminal, one line per room otherwise (logs, the journal)."""
    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=0, unit="room", desc="exploring", file=sys.stderr, leave=True)
    shown = 0
    try:
        while True:
            result = client.poll(handle)
            feedback = list(handle.feedback)
            if progress and len(feedback) > shown:
                for fb in feedback[shown:]:
                    if isinstance(fb, ExploreFeedback):
                        _show_progress(bar, fb)
                shown = len(feedback)
            if result is not None:
                return result
            wake.wait(0.1)  # results wake us at once; 0.1 s keeps the progress fresh
            wake.clear()
    finally:
        if bar is not None:
            bar.close()


def _show_progress(bar: Any, fb: ExploreFeedback) -> None:
    visited, total = fb.rooms_visited, fb.rooms_total
    room, objects = fb.room, fb.objects
    if bar is not None:
        bar.total = total
        bar.n = visited
        bar.set_postfix(room=room or "-", objects=objects)
        bar.refresh()
    elif room:
        print(
            f"exploring {room}: {visited}/{total} rooms done, {objects} objects found so far",
            file=sys.stderr,
            flush=True,
        )


def explore_scene(scene: Scene, cfg: AppConfig, graph_path: str | Path | None = None) -> SceneGraph:
    """The P-DSG of ``scene`` as the robot builds it by exploring (saved if ``graph_path``)."""
    return run_exploration(scene, cfg, graph_path).graph


def cache_key(scene_path: str | Path, cfg: AppConfig) -> str:
    """Content hash of the scene file plus every setting that changes the graph."""
    h = hashlib.sha256(Path(scene_path).read_bytes())
    shaping = {
        "explore": explore_settings(cfg).model_dump(),
        "sim": {"radius": cfg.robot.radius, "resolution": cfg.robot.map_resolution},
        "navigation": cfg.navigation.model_dump(),
    }
    h.update(json.dumps(shaping, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def cached_graph(scene_path: str | Path, cfg: AppConfig, cache_dir: str | Path) -> SceneGraph:
    """Explore the scene once; later calls with the same file and settings load the graph."""
    scene_path = Path(scene_path)
    path = (
        Path(cache_dir).expanduser() / f"pdsg-{scene_path.stem}-{cache_key(scene_path, cfg)}.json"
    )
    if path.exists():
        try:
            return SceneGraph.load(path)
        except GraphFileError:
            pass  # a damaged cache entry is rebuilt, never trusted
    path.parent.mkdir(parents=True, exist_ok=True)
    return explore_scene(load_scene(scene_path), cfg, path)


# --- the command -------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scene",
        type=Path,
        default=example_scene_path(),
        help="scene file to explore (default: the example home)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="where the P-DSG goes (default <state_dir>/pdsg.json)",
    )
    parser.add_argument(
        "--state-dir", type=Path, default=None, help="state directory (default: robot.state_dir)"
    )
    parser.add_argument(
        "--picture",
        type=Path,
        default=None,
        help="picture of the home with the objects found (default: next to --out, .png)",
    )
    parser.add_argument("--no-picture", action="store_true", help="do not draw the picture")
    parser.add_argument(
        "--evaluate",
        metavar="SEEDS",
        default=None,
        help="instead: explore the procedural homes of these seeds (e.g. 0-5 or 1,4), print "
        "how well each P-DSG matches the home (objects seen, position errors, time); saves nothing",
    )


def main(args: argparse.Namespace, cfg: AppConfig) -> int:
    if args.evaluate is not None:
        return _evaluate_command(args.evaluate, cfg)
    scene = load_scene(args.scene)
    out = args.out if args.out is not None else state_dir(cfg, args.state_dir) / "pdsg.json"
    out = Path(out).expanduser()
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        run = run_exploration(scene, cfg, out, progress=True)
    except ExploreError as exc:
        print(f"home-emergency: error: {exc}", file=sys.stderr)
        return 1
    print(summary(scene, run))
    print(f"P-DSG written to {out}")
    if run.info is not None:
        save_home_map(out.parent / "map.json", run.info)
        print(f"map written to {out.parent / 'map.json'}")
    if not args.no_picture:
        picture = args.picture if args.picture is not None else out.with_suffix(".png")
        draw_exploration(scene, run, picture)
        print(f"picture written to {picture}")
    return 0


def summary(scene: Scene, run: Exploration) -> str:
    """Rooms, places, objects per room, and how many of the scene's objects were seen."""
    g = run.graph
    r = run.result
    lines = [
        f"Explored {scene.name!r} in {run.wall_s:.1f} s: {len(r.rooms_visited)}/{len(g.rooms)} "
        f"rooms visited, {r.steps} steps, {r.frames} semantic frames.",
        f"P-DSG: {len(g.rooms)} rooms, {len(g.places)} places, {len(g.objects)} objects, "
        f"{len(g.intra_edges)} intra-layer and {len(g.inter_edges)} inter-layer edges.",
    ]
    for room in g.rooms:
        objs = g.objects_in(room.id)
        names = ", ".join(sorted(o.category for o in objs)) or "-"
        lines.append(
            f"  {room.symbol:>3} {room.id:<14} {room.type:<12} {len(objs):>2} objects: {names}"
        )
    for room_id, why in r.rooms_unreachable.items():
        lines.append(f"  not visited: {room_id} ({why})")
    found = {o.id for o in g.objects}
    scene_ids = [o.id for o in scene.objects]
    missed = [i for i in scene_ids if i not in found]
    lines.append(
        f"Seen {len(scene_ids) - len(missed)} of the scene's {len(scene_ids)} objects"
        + (f"; not seen: {', '.join(missed)}" if missed else ".")
    )
    return "\n".join(lines)


def draw_exploration(scene: Scene, run: Exploration, path: str | Path) -> None:
    """The home, the robot's route, found objects (estimated footprints) and the ones missed."""
    from matplotlib.patches import Rectangle

    from sim_backend.drawing import draw_home

    traj = list(run.result.trajectory)
    fig = draw_home(
        scene, None, trajectory=traj, title=f"explored: {scene.name}", label_objects=False
    )
    ax = fig.axes[0]
    for o in run.graph.objects:
        (x, y), (w, d) = o.position, o.size
        ax.add_patch(
            Rectangle(
                (x - w / 2, y - d / 2), w, d, fill=False, edgecolor="#1f77b4", lw=1.2, zorder=7
            )
        )
        ax.plot([x], [y], marker="x", color="#1f77b4", ms=5, zorder=8)
        ax.text(x, y + 0.12, o.category, fontsize=5, ha="center", color="#1f4f7f", zorder=8)
    found = {o.id for o in run.graph.objects}
    missed = [o for o in scene.objects if o.id not in found]
    if missed:
        ax.plot(
            [o.position[0] for o in missed],
            [o.position[1] for o in missed],
            "o",
            mfc="none",
            mec="#d62728",
            ms=7,
            zorder=8,
            label="not seen",
        )
    ax.plot([], [], "x", color="#1f77b4", label="seen (estimated footprint)")
    ax.legend(loc="upper right", fontsize=7)
    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", dpi=110)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(Path(path), buf.getvalue())


# --- how good is the graph? (simulation only: compares with the scene's ground truth) -----


def evaluate(scene: Scene, cfg: AppConfig) -> dict[str, Any]:
    """Explore ``scene`` and compare the objects found with its (privileged) object list.

    Objects with no height are not counted: the camera cannot see them, by design."""
    run = run_exploration(scene, cfg)
    truth = {o.id: o for o in scene.objects if o.height > 0.0}
    found = {o.id: o for o in run.graph.objects}
    errors = [math.dist(o.position, truth[i].position) for i, o in found.items() if i in truth]
    return {
        "home": scene.name,
        "rooms": len(scene.rooms),
        "rooms_visited": len(run.result.rooms_visited),
        "objects": len(truth),
        "seen": len(errors),
        "invented": len([i for i in found if i not in truth]),
        "wrong_room": sum(1 for i, o in found.items() if i in truth and o.room != truth[i].room),
        "median_error_m": float(np.median(errors)) if errors else math.nan,
        "max_error_m": max(errors) if errors else math.nan,
        "steps": run.result.steps,
        "wall_s": run.wall_s,
    }


def parse_seeds(text: str) -> list[int]:
    """``"0-5"`` → 0…5, ``"1,4,9"`` → those; a clear error otherwise."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, sep, hi = part.strip().partition("-")
            seeds.extend(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    except ValueError as exc:
        raise ConfigError(f"--evaluate {text!r}: expected seeds like 0-5 or 1,4,9") from exc
    if not seeds:
        raise ConfigError(f"--evaluate {text!r}: no seeds")
    return seeds


def _evaluate_command(text: str, cfg: AppConfig) -> int:
    from sim_backend.homegen import generate_home

    rows = [evaluate(generate_home(seed), cfg) for seed in parse_seeds(text)]
    head = (
        f"{'home':<16} {'rooms':>7} {'seen':>9} {'invented':>8} {'wrong room':>10} "
        f"{'err median':>10} {'err max':>8} {'steps':>6} {'wall s':>7}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['home']:<16} {r['rooms_visited']:>3}/{r['rooms']:<3} "
            f"{r['seen']:>4}/{r['objects']:<4} "
            f"{r['invented']:>8} {r['wrong_room']:>10} {r['median_error_m']:>9.2f}m "
            f"{r['max_error_m']:>7.2f}m {r['steps']:>6} {r['wall_s']:>7.1f}"
        )
    seen = sum(r["seen"] for r in rows) / max(1, sum(r["objects"] for r in rows))
    rooms = sum(r["rooms_visited"] for r in rows) / max(1, sum(r["rooms"] for r in rows))
    print(
        f"{len(rows)} homes: {100 * rooms:.0f}% of rooms visited, "
        f"{100 * seen:.0f}% of objects seen; "
        f"medians: position error {np.nanmedian([r['median_error_m'] for r in rows]):.2f} m, "
        f"{np.median([r['steps'] for r in rows]):.0f} steps, "
        f"{np.median([r['wall_s'] for r in rows]):.1f} s per home"
    )
    return 0

"""``home-emergency bench``: run agents over HomeEmergency episodes and tabulate.

    home-emergency bench --generate 64 --agents ours,df,oracle,random --workers 2 --out DIR
    home-emergency bench --episodes FILE --agents df --out DIR [--limit N] [--trajectory ID]
    home-emergency bench --compare DIR [DIR ...]     # earlier runs side by side

Every (agent, episode) pair runs in a process pool ('spawn' context: Zenoh
sessions must not be forked; each ``ours`` episode opens its own embedded
session). Results are appended to ``DIR/episodes.jsonl`` as they finish, so an
interrupted run loses nothing and a rerun skips the pairs already done. At the
end: ``results.json`` / ``.csv`` / ``.md``, ``metrics.png`` and ``outcomes.png``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from interfaces.validation import validate
from sim_backend.agents import BaselineSettings
from sim_backend.bench.executor import Executor, make_executor
from sim_backend.episode import (
    Episode,
    EpisodeError,
    check_in_scene,
    load_episodes,
    save_episodes,
)
from sim_backend.metrics import (
    CLASSES,
    EpisodeResult,
    aggregate,
    breakdown_table,
    nearest_view,
    result_from_world,
    targets_table,
)
from sim_backend.scene import Scene, SceneError, load_scene
from sim_backend.world import DIRECTION_MODES, SimSettings
from world_model.confirmation import CONFIRMATION_MODES, ConfirmationPolicy

ALL_AGENTS = ("ours", "df", "sweep", "random", "oracle", "ppo", "ffo")
# A pair that runs longer than this is stopped and recorded as an error with its stack.
PAIR_LIMIT_S = 300.0
RESULTS_FILE = "episodes.jsonl"
GENERATED_FILE = "benchmark_episodes.jsonl"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--episodes", type=Path, help="episodes file (JSON Lines)")
    src.add_argument(
        "--compare",
        type=Path,
        nargs="+",
        metavar="DIR",
        help="print one table of earlier runs' results (e.g. one per --inference) and exit; "
        "with --out, also draw them as a forest plot (compare.png)",
    )
    src.add_argument(
        "--breakdown",
        type=Path,
        nargs="+",
        metavar="DIR",
        help="print why each earlier run's agents missed emergencies (never heard, never in "
        "view, verifier, not confirmed, alert elsewhere) and exit",
    )
    src.add_argument(
        "--targets",
        type=Path,
        nargs="+",
        metavar="DIR",
        help="print ours' headline ratios against df and the oracle, with paired-bootstrap "
        "95 %% intervals, from earlier runs' results (merged; the same episodes) and exit",
    )
    src.add_argument(
        "--generate",
        type=int,
        metavar="N",
        help="generate N episodes (and N // 32 homes, at least 1) into --out",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed for --generate (default 0)")
    parser.add_argument(
        "--sigma",
        type=float,
        default=0.05,
        help="--generate: heatmap noise std (default 0.05; the research's table adds 0.15, 1.0)",
    )
    parser.add_argument(
        "--periodic-falls",
        action="store_true",
        help="--generate: falls call for help periodically (the research's ablation row)",
    )
    parser.add_argument(
        "--agents",
        default="ours,df,sweep,random,oracle",
        help=f"comma-separated, from {', '.join(ALL_AGENTS)}",
    )
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument(
        "--executor",
        default="local",
        help="where pairs run: local (process pool, default), dask-local (a Dask cluster "
        "on 127.0.0.1 with --workers processes) or a Dask scheduler address tcp://HOST:PORT",
    )
    parser.add_argument("--out", type=Path, help="output directory (required to run)")
    parser.add_argument(
        "--inference", default=None, help="inference preset for 'ours' (default: the config's)"
    )
    parser.add_argument("--limit", type=int, default=None, help="only the first N episodes")
    parser.add_argument(
        "--learned-weights",
        type=Path,
        default=None,
        metavar="DIR",
        help="ppo/ffo: the folder with ppo.pt and ffo.pt from `train` (default: the shipped ones)",
    )
    parser.add_argument(
        "--confirm-views",
        type=int,
        default=None,
        help="agreeing views before an alert, for every agent (1 = the first 'yes'; default "
        "4); implies --confirm-mode count",
    )
    parser.add_argument(
        "--confirm-mode",
        choices=CONFIRMATION_MODES,
        default=None,
        help="confirmation for every agent: count (agreeing views in a row) or sequential "
        "(a sequential test over the verifier's answers; default: the config's)",
    )
    parser.add_argument(
        "--direction",
        choices=DIRECTION_MODES,
        default="noisy",
        help="direction in the audio header: exact pseudo-truth, noisy (von Mises, "
        "default) or estimated (SRP-PHAT on the rendered microphone signals)",
    )
    parser.add_argument(
        "--trajectory",
        default=None,
        metavar="EPISODE_ID",
        help="also draw each agent's path in this episode",
    )


# --- running one pair (in a worker) ---------------------------------------------------

# How ``ours`` runs: the full composition (tree, skills, world model) is built by the
# application on top of this package, which hands in its episode runner; the benchmark
# never imports the application.
OursRunner = Callable[..., Any]  # (scene, episode, cfg, sim settings) -> the episode's run

_CFG: Any = None
_OURS: OursRunner | None = None
_SIM: SimSettings | None = None
_BASELINE: BaselineSettings | None = None
_SCENES: dict[str, Scene] = {}


class PairTimeout(Exception):
    """A pair ran past the per-pair limit (raised inside it, so its stack shows where)."""


def _on_alarm(signum: int, frame: Any) -> None:
    raise PairTimeout(f"pair ran past {PAIR_LIMIT_S:.0f} s")


def _init_worker(
    cfg: Any,
    ours: OursRunner | None,
    sim: SimSettings | None = None,
    baseline: BaselineSettings | None = None,
) -> None:
    global _CFG, _OURS, _SIM, _BASELINE
    _CFG = cfg
    _OURS = ours
    _SIM = sim
    _BASELINE = baseline
    import logging

    logging.getLogger().setLevel(logging.ERROR)


_GRIDS: dict[str, tuple[Scene, Any]] = {}


def _grid(scene: Scene) -> Any:
    """The scene's map, rasterised once per worker (its geodesic graphs are cached on it)."""
    from sim_backend.raster import rasterize

    hit = _GRIDS.get(scene.name)
    if hit is None or hit[0] is not scene:
        if len(_GRIDS) > 8:
            _GRIDS.clear()
        hit = (scene, rasterize(scene, SimSettings().map_resolution))
        _GRIDS[scene.name] = hit
    return hit[1]


def _scene(path: str) -> Scene:
    if path not in _SCENES:
        _SCENES[path] = load_scene(path)
    return _SCENES[path]


def run_pair(
    agent: str,
    scene: Scene,
    episode: Episode,
    cfg: Any,
    ours: OursRunner | None = None,
    sim: SimSettings | None = None,
    baseline: BaselineSettings | None = None,
) -> tuple[EpisodeResult, Any]:
    """Run one agent on one episode; returns the result and the finished SimWorld.

    ``ours`` runs an episode with the full composition; it is required for the
    ``ours`` agent (``home-emergency bench`` passes it).
    """
    if agent != "ours":
        from sim_backend.agents import run_baseline

        return run_baseline(agent, scene, episode, sim=sim, grid=_grid(scene), settings=baseline)
    if ours is None:
        raise ValueError("the 'ours' agent needs the application's episode runner")
    run = ours(scene, episode, cfg, sim)
    w = run.world
    out = run.outcome
    ws = w.settings
    goal = nearest_view(
        scene,
        w.grid,
        episode,
        ws.robot_radius,
        w.camera,
        ws.success_min_fraction,
        ws.success_max_distance,
        ws.turn_deg,
    )
    outcome = out.outcome if out is not None else "failed"
    # The confirmed view, where the tree's record keeps it (room-only detection without).
    incident = getattr(run, "runner_incident", None)
    found = getattr(incident, "found", None)
    if found is None:
        found = getattr(getattr(incident, "report", None), "finding", None)
    # A typed record (VerifyResult, CouldNotVerify) or a plain dict: both name the point.
    point = (
        found.get("view_point") if isinstance(found, dict) else getattr(found, "view_point", None)
    )
    result = result_from_world(
        w,
        "ours",
        outcome,
        outcome == "alert",
        out.alert_room if out is not None else None,
        run.wall_s,
        goal,
        (float(point[0]), float(point[1])) if point else None,
    )
    return result, w


def _task(job: tuple[tuple[str, ...], dict[str, Any], str]) -> list[dict[str, Any]]:
    """Every agent on one episode, in one worker: the episode's nearest good view and
    map are computed once and shared (the agents' own work is timed per pair)."""
    agents, doc, scene_path = job
    return [_pair(agent, doc, scene_path) for agent in agents]


def _pair(agent: str, doc: dict[str, Any], scene_path: str) -> dict[str, Any]:
    from sim_backend.episode import parse_episode

    episode = parse_episode(doc)
    t0 = time.perf_counter()
    # A stuck pair is stopped where it is, recorded with its stack, and the run goes on:
    # by SIGALRM in a worker's main thread, else (a Dask task thread) by an exception
    # a timer raises in the pair's thread.
    use_alarm = threading.current_thread() is threading.main_thread()
    timer: threading.Timer | None = None
    if use_alarm:
        old = signal.signal(signal.SIGALRM, _on_alarm)
        signal.setitimer(signal.ITIMER_REAL, PAIR_LIMIT_S)
    else:
        timer = threading.Timer(PAIR_LIMIT_S, _interrupt, (threading.get_ident(),))
        timer.daemon = True
        timer.start()
    try:
        result, _ = run_pair(agent, _scene(scene_path), episode, _CFG, _OURS, _SIM, _BASELINE)
        # The pair's whole cost, metrics included, is what throughput should count.
        result = replace(result, wall_s=round(time.perf_counter() - t0, 4))
    except Exception as exc:  # one broken episode must not stop the benchmark
        why = str(exc) or (
            f"pair ran past {PAIR_LIMIT_S:.0f} s" if isinstance(exc, PairTimeout) else ""
        )
        return {
            "error": f"{agent} {episode.id}: {type(exc).__name__}: {why}",
            "stack": traceback.format_exc(limit=30),
            "agent": agent,
            "episode_id": episode.id,
            "wall_s": time.perf_counter() - t0,
        }
    finally:
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, old)
        elif timer is not None:
            timer.cancel()
    return result.to_json()


def _interrupt(thread_id: int) -> None:
    """Raise PairTimeout in thread ``thread_id`` at its next Python instruction."""
    import ctypes

    ctypes.pythonapi.PyThreadState_SetAsyncExc(
        ctypes.c_ulong(thread_id), ctypes.py_object(PairTimeout)
    )


# --- the command -------------------------------------------------------------------------


def _with_preset(cfg: Any, name: str | None) -> Any:
    if name is None:
        return cfg
    inference = validate(
        type(cfg.inference), {**cfg.inference.model_dump(), "preset": name}, "--inference"
    )
    return cfg.model_copy(update={"inference": inference})


def _parse_agents(text: str) -> list[str]:
    agents = [a.strip() for a in text.split(",") if a.strip()]
    bad = [a for a in agents if a not in ALL_AGENTS]
    if bad or not agents:
        raise ValueError(f"--agents: expected names from {', '.join(ALL_AGENTS)}, got {text!r}")
    return list(dict.fromkeys(agents))


def _generate(
    n: int, seed: int, out: Path, sigma: float = 0.05, periodic_falls: bool = False
) -> Path:
    from sim_backend.episodegen import generate_episodes
    from sim_backend.homegen import generate_homes

    if n < 1:
        raise ValueError(f"--generate: expected at least 1 episode, got {n}")
    paths = generate_homes(max(1, n // 32), seed, out / "homes")
    scenes = [(p.relative_to(out).as_posix(), load_scene(p)) for p in paths]
    episodes = generate_episodes(
        scenes, n, seed, sigma=sigma, periodic_falls=periodic_falls, progress=True
    )
    target = out / GENERATED_FILE
    save_episodes(episodes, target)
    return target


def read_results(path: Path) -> list[EpisodeResult]:
    """The results recorded so far (a torn last line from an interrupt is skipped)."""
    out: list[EpisodeResult] = []
    if not path.exists():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            doc = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(doc, dict) and "error" not in doc:
            out.append(EpisodeResult.from_json(doc))
    return out


def compare_table(dirs: Sequence[Path], agent: str = "ours") -> str:
    """One row per run directory: its inference preset (or name), the metrics, steps to alert."""
    head = (
        "| inference | n | Falls AG SR | Falls AG SPL | Falls EDFNR | Falls EDFPR "
        "| Fires AG SR | Fires AG SPL | Fires EDFNR | Fires EDFPR | steps to alert | ep/min |"
    )
    lines = [head, "|" + "---|" * 12]
    for d in dirs:
        path = d / "results.json"
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            s = doc[agent]
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: cannot read results ({exc})") from exc
        except KeyError:
            raise ValueError(f"{path}: no results for agent {agent!r}") from None
        name = doc.get("_run", {}).get("inference") or d.name
        cells = [str(name), str(s["all"]["n"]), *_metric_cells(s)]
        steps = s["all"].get("mean_steps_to_alert")
        cells.append("–" if steps is None or steps != steps else f"{steps:.0f}")
        cells.append(f"{s.get('episodes_per_minute', 0.0):.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def breakdown_report(dirs: Sequence[Path]) -> str:
    """The miss-cause table of each run directory's ``episodes.jsonl``."""
    parts = []
    for d in dirs:
        path = d / "episodes.jsonl"
        if not path.exists():
            raise ValueError(f"{path}: no such results file")
        results = read_results(path)
        if results and not any(r.looks_recorded for r in results):
            raise ValueError(
                f"{path}: recorded before the verifier's looks were kept; run the bench again"
            )
        parts += [f"## {d}", "", breakdown_table(results), ""]
    return "\n".join(parts)


def targets_report(dirs: Sequence[Path]) -> str:
    """``ours`` against ``df`` and the oracle over the run directories' results, merged
    (a later directory's record of the same pair wins)."""
    merged: dict[tuple[str, str], EpisodeResult] = {}
    for d in dirs:
        path = d / "episodes.jsonl"
        if not path.exists():
            raise ValueError(f"{path}: no such results file")
        merged.update({(r.agent, r.episode_id): r for r in read_results(path)})
    return targets_table(list(merged.values()))


def _print_report(report: Callable[[Sequence[Path]], str], dirs: Sequence[Path]) -> int:
    """Print a report on earlier runs; a bad directory is a user error (status 2)."""
    try:
        print(report(dirs))
    except ValueError as exc:
        print(f"home-emergency: error: {exc}", file=sys.stderr)
        return 2
    return 0


def main(args: argparse.Namespace, cfg: Any, ours: OursRunner | None = None) -> int:
    if getattr(args, "targets", None):
        return _print_report(targets_report, args.targets)
    if getattr(args, "breakdown", None):
        return _print_report(breakdown_report, args.breakdown)
    if args.compare:
        try:
            print(compare_table(args.compare))
            if args.out is not None:
                picture = plot_compare(args.compare, Path(args.out) / "compare.png")
                print(f"forest plot: {picture}", file=sys.stderr)
        except ValueError as exc:
            print(f"home-emergency: error: {exc}", file=sys.stderr)
            return 2
        return 0
    try:
        agents = _parse_agents(args.agents)
        if args.workers < 1:
            raise ValueError(f"--workers: expected at least 1, got {args.workers}")
        if args.limit is not None and args.limit < 1:
            raise ValueError(f"--limit: expected at least 1, got {args.limit}")
        if args.out is None:
            raise ValueError("--out: required (the directory for the results)")
        executor = make_executor(getattr(args, "executor", "local"), args.workers)
        out: Path = args.out
        out.mkdir(parents=True, exist_ok=True)
        generated = args.generate is not None
        if args.sigma < 0:
            raise ValueError(f"--sigma: expected a value >= 0, got {args.sigma}")
        ep_file = (
            _generate(args.generate, args.seed, out, args.sigma, args.periodic_falls)
            if generated
            else args.episodes
        )
        episodes = load_episodes(ep_file)
        if args.limit is not None:
            episodes = episodes[: args.limit]
        if not episodes:
            raise ValueError(f"{ep_file}: no episodes")
        base = Path(ep_file).resolve().parent
        scene_paths = {e.id: str(e.scene_path(base)) for e in episodes}
        # Fail early, naming the bad file and field: each scene, then each episode in it.
        scenes = {p: load_scene(p) for p in sorted(set(scene_paths.values()))}
        for ep in episodes:
            check_in_scene(ep, scenes[scene_paths[ep.id]], f"{ep_file}: {ep.id}")
    except (ValueError, EpisodeError, SceneError, OSError) as exc:
        print(f"home-emergency: error: {exc}", file=sys.stderr)
        return 2
    cfg = _with_preset(cfg, args.inference)
    # A number of agreeing views is the count rule's: asking for one means that rule.
    confirm_mode = args.confirm_mode or ("count" if args.confirm_views is not None else None)
    if confirm_mode == "sequential" and args.confirm_views is not None:
        print(
            "home-emergency: error: --confirm-views: applies to --confirm-mode count only "
            "(the sequential test decides how many views it needs)",
            file=sys.stderr,
        )
        return 2
    policy = ConfirmationPolicy(
        mode=confirm_mode or ConfirmationPolicy.mode,
        views=args.confirm_views or ConfirmationPolicy.views,
    )
    if hasattr(cfg, "tree"):
        # One policy for every agent: the tree's, which the baselines then use too.
        mode = {"confirm_mode": confirm_mode} if confirm_mode else {}
        views = {"confirm_views": args.confirm_views} if args.confirm_views is not None else {}
        tree = validate(
            type(cfg.tree),
            {**cfg.tree.model_dump(), **views, **mode},
            "--confirm-views",
        )
        cfg = cfg.model_copy(update={"tree": tree})
        policy = tree.confirmation
    sim = SimSettings(direction=args.direction)
    baseline = BaselineSettings(policy=policy, learned_weights=str(args.learned_weights or ""))
    results_path = out / RESULTS_FILE
    done = {(r.agent, r.episode_id) for r in read_results(results_path)}
    # Grouped by scene so each worker mostly reuses the scenes it has loaded.
    # One job an episode (its agents together), grouped by scene so each worker mostly
    # reuses the scenes it has loaded; "ours" last, so the shared metric work is not its.
    order = sorted(agents, key=lambda a: a == "ours")
    jobs = [
        (todo, json.loads(json.dumps(e.to_json())), scene_paths[e.id])
        for e in sorted(episodes, key=lambda e: scene_paths[e.id])
        if (todo := tuple(a for a in order if (a, e.id) not in done))
    ]
    t0 = time.perf_counter()
    errors = _run_jobs(jobs, cfg, ours, executor, results_path, sim, baseline)
    run_s = time.perf_counter() - t0
    ids = {e.id for e in episodes}
    results = [r for r in read_results(results_path) if r.episode_id in ids and r.agent in agents]
    summary = summarise(results, agents, args.workers)
    summary["_run"] = {
        "episodes_file": str(ep_file),
        "episodes": len(episodes),
        "workers": args.workers,
        "pairs_run": sum(len(j[0]) for j in jobs),
        "run_s": round(run_s, 2),
        "errors": errors,
        "inference": args.inference or cfg.inference.preset,
        "confirm_views": policy.views,
        "confirm_mode": policy.mode,
        "direction": sim.direction,
    }
    write_outputs(out, summary, results, agents)
    if args.trajectory:
        match = [e for e in episodes if e.id == args.trajectory]
        if not match:
            print(
                f"home-emergency: error: --trajectory: no episode {args.trajectory!r}",
                file=sys.stderr,
            )
            return 2
        for a in agents:
            draw_trajectory(a, match[0], _scene(scene_paths[match[0].id]), cfg, out, ours)
    print(markdown_table(summary, agents))
    for e in errors[:10]:
        print(f"home-emergency: error: {e}", file=sys.stderr)
    return 0 if not errors else 1


def _run_jobs(
    jobs: list[tuple[tuple[str, ...], dict[str, Any], str]],
    cfg: Any,
    ours: OursRunner | None,
    executor: Executor,
    results_path: Path,
    sim: SimSettings | None = None,
    baseline: BaselineSettings | None = None,
) -> list[str]:
    from tqdm import tqdm

    errors: list[str] = []
    with (
        results_path.open("a", encoding="utf-8") as fh,
        tqdm(
            total=sum(len(j[0]) for j in jobs), desc="bench", unit="pair", disable=not jobs
        ) as bar,
    ):
        init_args = (cfg, ours, sim, baseline)
        for docs in executor.map_unordered(_task, jobs, _init_worker, init_args):
            for doc in docs:
                if "error" in doc:
                    errors.append(str(doc["error"]))
                fh.write(json.dumps(doc, separators=(",", ":")) + "\n")
            fh.flush()
            bar.update(len(docs))
    return errors


# --- summaries, tables and plots ---------------------------------------------------------


def summarise(
    results: Sequence[EpisodeResult], agents: Iterable[str], workers: int
) -> dict[str, Any]:
    """agent -> class -> metrics, plus throughput per agent."""
    out: dict[str, Any] = {}
    for a in agents:
        rs = [r for r in results if r.agent == a]
        agg: dict[str, Any] = aggregate(rs)
        mean_wall = sum(r.wall_s for r in rs) / len(rs) if rs else math.nan
        agg["mean_wall_s"] = round(mean_wall, 4)
        # Throughput of this run's pool on this agent's episodes.
        rate = 60.0 * workers / mean_wall if rs and mean_wall > 0 else 0.0
        agg["episodes_per_minute"] = round(rate, 2)
        out[a] = agg
    return out


def _f(v: Any) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"


def _metric_cells(summary: dict[str, Any]) -> list[str]:
    """AG SR, AG SPL, EDFNR, EDFPR for falls then fires: the research tables' columns."""
    return [_f(summary[c][k]) for c in ("falls", "fires") for k in ("sr", "spl", "edfnr", "edfpr")]


def markdown_table(summary: dict[str, Any], agents: Sequence[str]) -> str:
    head = (
        "| Agent | Falls AG SR | Falls AG SPL | Falls EDFNR | Falls EDFPR "
        "| Fires AG SR | Fires AG SPL | Fires EDFNR | Fires EDFPR | n |"
    )
    lines = [head, "|" + "---|" * 10]
    for a in agents:
        s = summary[a]
        cells = [a, *_metric_cells(s)]
        cells.append(str(s["all"]["n"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _with_ci(block: dict[str, Any], key: str) -> str:
    v = block.get(key)
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    lo, hi = block[f"{key}_ci"]
    return f"{v:.2f} [{lo:.2f}, {hi:.2f}]"


def research_tables(summary: dict[str, Any], agents: Sequence[str]) -> str:
    """The research's tables: per class AG SR, AG SPL, step SPL, EDFNR, EDFPR with
    95 % intervals, and AG SR / SPL on positives and negatives separately."""
    out: list[str] = []
    for cls in ("falls", "fires"):
        out += [
            f"**{cls.capitalize()}**",
            "",
            "| Agent | AG SR | AG SPL | step SPL | EDFNR | EDFPR | AG SR + | AG SR − "
            "| AG SPL + | AG SPL − | collisions/ep | n |",
            "|" + "---|" * 12,
        ]
        for a in agents:
            b = summary[a][cls]
            pos, neg = b.get("positive", {}), b.get("negative", {})
            cells = [
                a,
                _with_ci(b, "sr"),
                _with_ci(b, "spl"),
                _with_ci(b, "step_spl"),
                _with_ci(b, "edfnr"),
                _with_ci(b, "edfpr"),
                _f(pos.get("sr")),
                _f(neg.get("sr")),
                _f(pos.get("spl")),
                _f(neg.get("spl")),
                _f(b.get("collisions_per_episode")),
                str(b["n"]),
            ]
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def write_outputs(
    out: Path, summary: dict[str, Any], results: Sequence[EpisodeResult], agents: Sequence[str]
) -> None:
    from interfaces.files import atomic_write_text

    atomic_write_text(out / "results.json", json.dumps(summary, indent=2, allow_nan=True) + "\n")
    buf = io.StringIO()
    w = csv.writer(buf)
    keys = [
        "sr",
        "sr_ci",
        "spl",
        "spl_ci",
        "edfnr",
        "edfnr_ci",
        "edfpr",
        "edfpr_ci",
        "n",
        "collisions",
        "mean_steps",
    ]
    w.writerow(["agent", "class", *keys])
    for a in agents:
        for c in CLASSES:
            row = summary[a][c]
            w.writerow(
                [
                    a,
                    c,
                    *[
                        ";".join(f"{x:.4f}" for x in row[k]) if isinstance(row[k], list) else row[k]
                        for k in keys
                    ],
                ]
            )
    atomic_write_text(out / "results.csv", buf.getvalue())
    md = [
        "# HomeEmergency benchmark results",
        "",
        markdown_table(summary, agents),
        "",
        research_tables(summary, agents),
        "",
        "AG SR / AG SPL: navigated to a good view of the source (≥ 4 % of the frame, ≤ 3 m, "
        "line of sight), oracle stopping; EDFNR: positives with no alert at the source; "
        "EDFPR: negatives reported. Brackets: 95 % intervals.",
        "",
        "## Why emergencies were missed",
        "",
        breakdown_table(results),
        "",
    ]
    atomic_write_text(out / "results.md", "\n".join(md))
    plot_metrics(summary, agents, out / "metrics.png")
    plot_outcomes(results, agents, out / "outcomes.png")


# The research's metrics, split by which way is better so no chart mixes them.
HIGHER_IS_BETTER = (("sr", "AG SR"), ("spl", "AG SPL"))
LOWER_IS_BETTER = (("edfnr", "EDFNR (missed emergencies)"), ("edfpr", "EDFPR (false alarms)"))


def _ci(s: dict[str, Any], m: str) -> tuple[float, float, float] | None:
    """(rate, below, above) for error bars; None where no episode measures it."""
    v = s.get(m)
    if v is None or math.isnan(v):
        return None
    lo, hi = s.get(f"{m}_ci") or (v, v)
    return float(v), max(0.0, v - lo), max(0.0, hi - v)


def plot_metrics(summary: dict[str, Any], agents: Sequence[str], path: Path) -> None:
    """Bars with 95 % intervals: higher-is-better metrics on the top row, lower-is-better
    on the bottom, one column per emergency class, n in every title."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7), constrained_layout=True)
    axes = fig.subplots(2, 2, sharey=True)
    width = 0.8 / max(1, len(agents))
    for row, (metrics, how) in enumerate(
        ((HIGHER_IS_BETTER, "higher is better ↑"), (LOWER_IS_BETTER, "lower is better ↓"))
    ):
        for col, cls in enumerate(("falls", "fires")):
            ax = axes[row][col]
            ns = sorted({int(summary[a][cls]["n"]) for a in agents})
            for i, a in enumerate(agents):
                s = summary[a][cls]
                cells = [(k, _ci(s, m)) for k, (m, _) in enumerate(metrics)]
                shown = [(k, c) for k, c in cells if c is not None]
                xs = [k + (i - (len(agents) - 1) / 2) * width for k, _ in shown]
                ax.bar(
                    xs,
                    [c[0] for _, c in shown],
                    width,
                    yerr=[[c[1] for _, c in shown], [c[2] for _, c in shown]],
                    capsize=2,
                    label=a,
                    color=f"C{i}",
                )
            if not any(_ci(summary[a][cls], m) for a in agents for m, _ in metrics):
                ax.text(0.5, 0.5, "no episodes", ha="center", transform=ax.transAxes)
            ax.set_xticks(range(len(metrics)), [label for _, label in metrics])
            ax.set_xlim(-0.5, len(metrics) - 0.5)
            n = "/".join(str(v) for v in ns)
            ax.set_title(f"{cls.capitalize()}: {how} (n = {n} episodes per agent)", fontsize=10)
            ax.set_ylim(0, 1.05)
            ax.grid(axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("HomeEmergency benchmark: rates with 95 % intervals")
    _save(fig, path)


def _save(fig: Any, path: Path) -> None:
    from interfaces.files import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    atomic_write_bytes(path, buf.getvalue())


def plot_compare(dirs: Sequence[Path], path: Path, agent: str = "ours") -> Path:
    """A forest plot of earlier runs: one row per run, each metric's rate and 95 % interval."""
    from matplotlib.figure import Figure

    runs: list[tuple[str, dict[str, Any]]] = []
    for d in dirs:
        doc = json.loads((d / "results.json").read_text(encoding="utf-8"))
        runs.append((str(doc.get("_run", {}).get("inference") or d.name), doc[agent]))
    panels = [
        (m, label, cls)
        for m, label in HIGHER_IS_BETTER + LOWER_IS_BETTER
        for cls in ("falls", "fires")
    ]
    fig = Figure(figsize=(13, 1.6 + 0.45 * len(runs) * 2), constrained_layout=True)
    axes = fig.subplots(2, 4, sharey=True)
    for k, (m, label, cls) in enumerate(panels):
        ax = axes[k % 2][k // 2]
        for row, (_, s) in enumerate(runs):
            cell = _ci(s[cls], m)
            if cell is None:
                ax.text(0.02, row, "no episodes", va="center", fontsize=7, color="#666666")
                continue
            v, lo, hi = cell
            ax.errorbar(v, row, xerr=[[lo], [hi]], fmt="o", color="#1f3a5f", capsize=3)
        how = "↑ better" if (m, label) in HIGHER_IS_BETTER else "↓ better"
        n = "/".join(sorted({str(s[cls]["n"]) for _, s in runs}))
        ax.set_title(f"{cls.capitalize()} {label.split(' (')[0]} ({how}; n = {n})", fontsize=9)
        ax.set_xlim(0, 1)
        ax.grid(axis="x", alpha=0.3)
        ax.set_yticks(range(len(runs)), [name for name, _ in runs])
    axes[0][0].invert_yaxis()
    fig.suptitle(f"'{agent}' across runs: rate and 95 % interval per metric")
    _save(fig, path)
    return path


def plot_outcomes(results: Sequence[EpisodeResult], agents: Sequence[str], path: Path) -> None:
    """One dot per episode and agent: seen or not (fill), reported correctly or not (colour)."""
    from matplotlib.figure import Figure

    ids = sorted({r.episode_id for r in results})
    col = {e: i for i, e in enumerate(ids)}
    fig = Figure(
        figsize=(max(6.0, min(30.0, len(ids) * 0.05 + 2)), 1.2 + 0.5 * len(agents)),
        constrained_layout=True,
    )
    ax = fig.subplots()
    for row, a in enumerate(agents):
        rs = [r for r in results if r.agent == a]
        calls = ((True, "tab:green", "right call"), (False, "tab:red", "wrong call"))
        for ok, colour, label in calls:
            sel = [r for r in rs if (r.reported == r.positive) == ok]
            seen = [r for r in sel if r.success]
            unseen = [r for r in sel if not r.success]
            ax.scatter(
                [col[r.episode_id] for r in seen],
                [row] * len(seen),
                s=14,
                c=colour,
                label=f"{label}, source seen" if row == 0 else None,
            )
            ax.scatter(
                [col[r.episode_id] for r in unseen],
                [row] * len(unseen),
                s=14,
                facecolors="none",
                edgecolors=colour,
                label=f"{label}, not seen" if row == 0 else None,
            )
    ax.set_yticks(range(len(agents)), list(agents))
    ax.set_xlabel("episode")
    ax.set_ylim(-0.5, len(agents) - 0.5)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.savefig(path, dpi=110)


def draw_trajectory(
    agent: str, episode: Episode, scene: Scene, cfg: Any, out: Path, ours: OursRunner | None = None
) -> Path:
    from sim_backend.drawing import draw_home

    result, world = run_pair(agent, scene, episode, cfg, ours)
    path = out / f"trajectory_{episode.id}_{agent}.png"
    draw_home(
        scene,
        path,
        grid=world.grid,
        trajectory=[(x, y) for x, y, _ in world.trajectory],
        source=episode.source.position,
        start=episode.start,
        title=f"{episode.id} · {agent}: {result.outcome}, seen={result.success}",
    )
    return path


__all__ = ["add_arguments", "main", "run_pair", "summarise", "markdown_table", "read_results"]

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
import multiprocessing as mp
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from interfaces.validation import validate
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
    nearest_view,
    result_from_world,
)
from sim_backend.scene import Scene, SceneError, load_scene

ALL_AGENTS = ("ours", "df", "oracle", "random")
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
        "--generate",
        type=int,
        metavar="N",
        help="generate N episodes (and N // 32 homes, at least 1) into --out",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed for --generate (default 0)")
    parser.add_argument(
        "--agents",
        default="ours,df,oracle,random",
        help=f"comma-separated, from {', '.join(ALL_AGENTS)}",
    )
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--out", type=Path, help="output directory (required to run)")
    parser.add_argument(
        "--inference", default=None, help="inference preset for 'ours' (default: the config's)"
    )
    parser.add_argument("--limit", type=int, default=None, help="only the first N episodes")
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
OursRunner = Callable[[Scene, Episode, Any], Any]

_CFG: Any = None
_OURS: OursRunner | None = None
_SCENES: dict[str, Scene] = {}


def _init_worker(cfg: Any, ours: OursRunner | None) -> None:
    global _CFG, _OURS
    _CFG = cfg
    _OURS = ours
    import logging

    logging.getLogger().setLevel(logging.ERROR)


def _scene(path: str) -> Scene:
    if path not in _SCENES:
        _SCENES[path] = load_scene(path)
    return _SCENES[path]


def run_pair(
    agent: str, scene: Scene, episode: Episode, cfg: Any, ours: OursRunner | None = None
) -> tuple[EpisodeResult, Any]:
    """Run one agent on one episode; returns the result and the finished SimWorld.

    ``ours`` runs an episode with the full composition; it is required for the
    ``ours`` agent (``home-emergency bench`` passes it).
    """
    if agent != "ours":
        from sim_backend.agents import run_baseline

        return run_baseline(agent, scene, episode)
    if ours is None:
        raise ValueError("the 'ours' agent needs the application's episode runner")
    run = ours(scene, episode, cfg)
    w = run.world
    out = run.outcome
    goal = nearest_view(
        scene,
        w.grid,
        episode,
        w.settings.robot_radius,
        w.camera,
        w.settings.view_min_fraction,
        w.settings.view_max_distance,
        w.settings.turn_deg,
    )
    shortest = goal.length if goal is not None else math.inf
    outcome = out.outcome if out is not None else "failed"
    result = result_from_world(
        w,
        "ours",
        outcome,
        outcome == "alert",
        out.alert_room if out is not None else None,
        run.wall_s,
        shortest,
    )
    return result, w


def _task(job: tuple[str, dict[str, Any], str]) -> dict[str, Any]:
    from sim_backend.episode import parse_episode

    agent, doc, scene_path = job
    episode = parse_episode(doc)
    t0 = time.perf_counter()
    try:
        result, _ = run_pair(agent, _scene(scene_path), episode, _CFG, _OURS)
        # The pair's whole cost, metrics included, is what throughput should count.
        result = replace(result, wall_s=round(time.perf_counter() - t0, 4))
    except Exception as exc:  # one broken episode must not stop the benchmark
        return {
            "error": f"{agent} {episode.id}: {type(exc).__name__}: {exc}",
            "agent": agent,
            "episode_id": episode.id,
            "wall_s": time.perf_counter() - t0,
        }
    return result.to_json()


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


def _generate(n: int, seed: int, out: Path) -> Path:
    from sim_backend.episodegen import generate_episodes
    from sim_backend.homegen import generate_homes

    if n < 1:
        raise ValueError(f"--generate: expected at least 1 episode, got {n}")
    paths = generate_homes(max(1, n // 32), seed, out / "homes")
    scenes = [(p.relative_to(out).as_posix(), load_scene(p)) for p in paths]
    episodes = generate_episodes(scenes, n, seed)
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


def main(args: argparse.Namespace, cfg: Any, ours: OursRunner | None = None) -> int:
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
        out: Path = args.out
        out.mkdir(parents=True, exist_ok=True)
        generated = args.generate is not None
        ep_file = _generate(args.generate, args.seed, out) if generated else args.episodes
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
    results_path = out / RESULTS_FILE
    done = {(r.agent, r.episode_id) for r in read_results(results_path)}
    # Grouped by scene so each worker mostly reuses the scenes it has loaded.
    jobs = [
        (a, json.loads(json.dumps(e.to_json())), scene_paths[e.id])
        for e in sorted(episodes, key=lambda e: scene_paths[e.id])
        for a in agents
        if (a, e.id) not in done
    ]
    t0 = time.perf_counter()
    errors = _run_jobs(jobs, cfg, ours, args.workers, results_path)
    run_s = time.perf_counter() - t0
    ids = {e.id for e in episodes}
    results = [r for r in read_results(results_path) if r.episode_id in ids and r.agent in agents]
    summary = summarise(results, agents, args.workers)
    summary["_run"] = {
        "episodes_file": str(ep_file),
        "episodes": len(episodes),
        "workers": args.workers,
        "pairs_run": len(jobs),
        "run_s": round(run_s, 2),
        "errors": errors,
        "inference": args.inference or cfg.inference.preset,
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
    jobs: list[tuple[str, dict[str, Any], str]],
    cfg: Any,
    ours: OursRunner | None,
    workers: int,
    results_path: Path,
) -> list[str]:
    from tqdm import tqdm

    errors: list[str] = []
    with (
        results_path.open("a", encoding="utf-8") as fh,
        tqdm(total=len(jobs), desc="bench", unit="ep", disable=not jobs) as bar,
    ):

        def record(doc: dict[str, Any]) -> None:
            if "error" in doc:
                errors.append(str(doc["error"]))
            fh.write(json.dumps(doc, separators=(",", ":")) + "\n")
            fh.flush()
            bar.update(1)

        if workers == 1 or len(jobs) <= 1:
            _init_worker(cfg, ours)
            for job in jobs:
                record(_task(job))
        else:
            ctx = mp.get_context("spawn")
            with ctx.Pool(workers, initializer=_init_worker, initargs=(cfg, ours)) as pool:
                for doc in pool.imap_unordered(_task, jobs, chunksize=1):
                    record(doc)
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
        "AG SR / AG SPL: source seen (oracle stopping); EDFNR: positives not reported; "
        "EDFPR: negatives reported.",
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

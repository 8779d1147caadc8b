"""``home-emergency sweep FILE.yaml``: a grid of benchmark runs into one results folder.

    out: out/sweep
    executor: local          # or dask-local, or tcp://HOST:PORT (a Dask scheduler)
    workers: 2
    episodes: {generate: 1152, seed: 0}     # or {file: path/to/episodes.jsonl}
    grid:
      seeds: [0]                 # episode-generation seeds (with `generate`)
      heatmap_sigma: [0.05]      # noise added to the given heatmap (with `generate`)
      periodic_falls: [false]    # a fallen person who keeps calling (with `generate`)
      inference: [paper, no-direction, no-label]   # presets for `ours`
      agents: [ours, df, sweep]

Every episode set (seed × σ × periodic) is generated once; ``ours`` runs once per
inference preset and every other agent once per episode set. Each cell is an
ordinary ``bench`` output folder (so a rerun resumes where it stopped), and the
sweep writes ``sweep.md`` (one table), ``sweep.json`` and ``sweep.png``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path
from typing import Any

import pydantic

from interfaces.validation import Document, DocumentError, validate
from sim_backend.bench import runner


class EpisodeSource(Document):
    generate: int | None = pydantic.Field(default=None, ge=1)
    seed: int = 0
    file: str | None = None

    @pydantic.model_validator(mode="after")
    def _one(self) -> EpisodeSource:
        if (self.generate is None) == (self.file is None):
            raise ValueError("give exactly one of `generate` and `file`")
        return self


class Grid(Document):
    seeds: list[int] = [0]
    heatmap_sigma: list[pydantic.NonNegativeFloat] = [0.05]
    periodic_falls: list[bool] = [False]
    inference: list[str] = ["default"]
    agents: list[str] = ["ours"]


class SweepFile(Document):
    out: str | None = None
    executor: str = "local"
    workers: int = pydantic.Field(default=2, ge=1)
    episodes: EpisodeSource
    # One grid (every combination), or a list of grids whose runs are joined.
    grid: list[Grid] = [Grid()]

    @pydantic.field_validator("grid", mode="before")
    @classmethod
    def _as_list(cls, v: Any) -> Any:
        return [v] if isinstance(v, dict) else v

    def grids(self) -> list[Grid]:
        return self.grid


def read_sweep(path: Path) -> SweepFile:
    from interfaces.documents import read_yaml

    sweep = validate(SweepFile, read_yaml(path, what="sweep file"), str(path))
    from world_model.inference_options import PRESETS

    for g in sweep.grids():
        bad = [a for a in g.agents if a not in runner.ALL_AGENTS]
        if bad:
            raise DocumentError(f"{path}: grid.agents: unknown agent(s) {', '.join(bad)}")
        bad = [p for p in g.inference if p not in PRESETS]
        if bad:
            raise DocumentError(f"{path}: grid.inference: unknown preset(s) {', '.join(bad)}")
    return sweep


def _episode_set(out: Path, seed: int, sigma: float, periodic: bool, n: int) -> Path:
    """Generate (once) the homes and episodes of one cell of the episode grid."""
    from sim_backend.episode import save_episodes
    from sim_backend.episodegen import generate_episodes
    from sim_backend.homegen import generate_homes
    from sim_backend.scene import load_scene

    folder = out / "episodes" / _set_tag(seed, sigma, periodic)
    target = folder / runner.GENERATED_FILE
    if target.exists():
        return target
    homes = out / "episodes" / f"homes-seed{seed}"
    paths = (
        sorted(homes.glob("home_*.json"))
        if homes.is_dir()
        else generate_homes(max(1, n // 32), seed, homes)
    )
    scenes = [(Path("..", p.parent.name, p.name).as_posix(), load_scene(p)) for p in paths]
    eps = generate_episodes(scenes, n, seed, sigma=sigma, periodic_falls=periodic)
    folder.mkdir(parents=True, exist_ok=True)
    save_episodes(eps, target)
    return target


def _bench_args(**kw: Any) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    runner.add_arguments(p)
    argv: list[str] = []
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    return p.parse_args(argv)


def cells(sweep: SweepFile) -> list[dict[str, Any]]:
    """Every run of the sweep (each once): its name, episode set, agents and preset."""
    seen: dict[str, dict[str, Any]] = {}
    for g in sweep.grids():
        for cell in _grid_cells(sweep, g):
            if cell["name"] in seen:
                merged = seen[cell["name"]]["agents"]
                merged.extend(a for a in cell["agents"] if a not in merged)
            else:
                seen[cell["name"]] = cell
    return list(seen.values())


def _grid_cells(sweep: SweepFile, g: Grid) -> list[dict[str, Any]]:
    gen = sweep.episodes.generate is not None
    sets = (
        list(itertools.product(g.seeds, g.heatmap_sigma, g.periodic_falls))
        if gen
        else [(sweep.episodes.seed, None, None)]
    )
    others = [a for a in g.agents if a != "ours"]
    out = []
    for seed, sigma, periodic in sets:
        tag = (
            _set_tag(seed, sigma, bool(periodic))
            if sigma is not None
            else Path(str(sweep.episodes.file)).stem
        )
        if "ours" in g.agents:
            for preset in g.inference:
                out.append(
                    {
                        "name": f"{tag}-ours-{preset}",
                        "set": (seed, sigma, periodic),
                        "agents": ["ours"],
                        "inference": preset,
                    }
                )
        if others:
            out.append(
                {"name": f"{tag}-baselines", "set": (seed, sigma, periodic), "agents": list(others)}
            )
    return out


def run_sweep(sweep: SweepFile, out: Path, cfg: Any, ours: runner.OursRunner | None) -> int:
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    status = 0
    todo = cells(sweep)
    for k, cell in enumerate(todo, 1):
        seed, sigma, periodic = cell["set"]
        if sweep.episodes.generate is not None:
            ep_file = _episode_set(out, seed, sigma, periodic, sweep.episodes.generate)
        else:
            ep_file = Path(str(sweep.episodes.file))
        print(f"[{k}/{len(todo)}] {cell['name']}", file=sys.stderr)
        reused = _reuse_pairs(out, cell, ep_file, todo[: k - 1])
        if reused:
            print(
                f"  {reused} pairs on identical episodes copied from earlier cells", file=sys.stderr
            )
        kw: dict[str, Any] = {
            "episodes": ep_file,
            "agents": ",".join(cell["agents"]),
            "workers": sweep.workers,
            "executor": sweep.executor,
            "out": out / cell["name"],
        }
        if "inference" in cell:
            kw["inference"] = cell["inference"]
        rc = runner.main(_bench_args(**kw), cfg, ours)
        if rc == 2:
            return 2
        status = max(status, rc)
        summary = json.loads((out / cell["name"] / "results.json").read_text(encoding="utf-8"))
        for agent in cell["agents"]:
            rows.append(
                {
                    "cell": cell["name"],
                    "seed": seed,
                    "heatmap_sigma": sigma,
                    "periodic_falls": periodic,
                    "agent": agent,
                    "inference": cell.get("inference", "–"),
                    "summary": summary[agent],
                }
            )
    _write(out, rows)
    return status


def _episode_lines(path: Path) -> dict[str, str]:
    """Episode id -> its line, canonicalised (key order and spacing do not matter)."""
    out = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip():
            doc = json.loads(line)
            out[str(doc["id"])] = json.dumps(doc, sort_keys=True)
    return out


def _reuse_pairs(
    out: Path, cell: dict[str, Any], ep_file: Path, earlier: list[dict[str, Any]]
) -> int:
    """Copy into ``cell``'s results the pairs an earlier cell ran on byte-identical
    episodes with the same agent and preset: every run is deterministic, so running
    them again would only cost time (a periodic-falls set differs from the plain set
    in its fall positives alone)."""
    mine = _episode_lines(ep_file)
    target = out / cell["name"] / runner.RESULTS_FILE
    have = {(r.agent, r.episode_id) for r in runner.read_results(target)}
    copied: list[str] = []
    for prev in earlier:
        if prev.get("inference") != cell.get("inference"):
            continue
        agents = set(prev["agents"]) & set(cell["agents"])
        prev_file = out / prev["name"] / runner.RESULTS_FILE
        if not agents or not prev_file.exists():
            continue
        theirs = _episode_lines(_episode_set_path(out, prev["set"], ep_file))
        same = {i for i, line in mine.items() if theirs.get(i) == line}
        for r in runner.read_results(prev_file):
            key = (r.agent, r.episode_id)
            if r.agent in agents and r.episode_id in same and key not in have:
                copied.append(json.dumps(r.to_json()))
                have.add(key)
    if copied:
        target.parent.mkdir(parents=True, exist_ok=True)
        with target.open("a", encoding="utf-8") as f:
            f.write("\n".join(copied) + "\n")
    return len(copied)


def _episode_set_path(out: Path, episode_set: tuple[Any, ...], fallback: Path) -> Path:
    seed, sigma, periodic = episode_set
    if sigma is None:
        return fallback
    return out / "episodes" / _set_tag(seed, sigma, periodic) / runner.GENERATED_FILE


def _set_tag(seed: int, sigma: float, periodic: bool) -> str:
    return f"seed{seed}-sigma{sigma:g}{'-periodic' if periodic else ''}"


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| agent | inference | seed | heatmap σ | periodic falls | n "
        "| Falls AG SR | Falls AG SPL | Falls EDFNR | Falls EDFPR "
        "| Fires AG SR | Fires AG SPL | Fires EDFNR | Fires EDFPR |"
    )
    lines = [head, "|" + "---|" * 14]
    for r in rows:
        s = r["summary"]
        sigma = "–" if r["heatmap_sigma"] is None else f"{r['heatmap_sigma']:g}"
        periodic = "–" if r["periodic_falls"] is None else ("yes" if r["periodic_falls"] else "no")
        cells = [
            r["agent"],
            str(r["inference"]),
            str(r["seed"]),
            sigma,
            periodic,
            str(s["all"]["n"]),
            *runner._metric_cells(s),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _write(out: Path, rows: list[dict[str, Any]]) -> None:
    from interfaces.files import atomic_write_text

    text = table(rows)
    atomic_write_text(out / "sweep.md", text + "\n")
    atomic_write_text(out / "sweep.json", json.dumps(rows, indent=1))
    print(text)
    _plot(rows, out / "sweep.png")


def _plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def label(r: dict[str, Any]) -> str:
        who = f"ours/{r['inference']}" if r["agent"] == "ours" else r["agent"]
        where = r["cell"].split("-ours")[0].split("-baselines")[0]
        return f"{who} ({where})"

    labels = [label(r) for r in rows]
    metrics = (
        ("falls", "sr", "Falls AG SR (higher is better)"),
        ("falls", "edfnr", "Falls EDFNR (lower is better)"),
        ("fires", "sr", "Fires AG SR (higher is better)"),
        ("fires", "edfnr", "Fires EDFNR (lower is better)"),
    )
    fig, axes = plt.subplots(1, 4, figsize=(15, 0.45 * len(rows) + 1.6), sharey=True)
    ys = list(range(len(rows)))[::-1]
    for ax, (cls, key, title) in zip(axes, metrics, strict=True):
        vals = [r["summary"][cls][key] for r in rows]
        ax.barh(ys, [v if v == v else 0.0 for v in vals], color="#4c78a8")
        ax.set_xlim(0, 1)
        ax.set_title(title, fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(ys, labels, fontsize=8)
    n = rows[0]["summary"]["all"]["n"] if rows else 0
    fig.suptitle(f"sweep: {len(rows)} runs, n = {n} episodes each")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args: argparse.Namespace, cfg: Any, ours: runner.OursRunner | None = None) -> int:
    try:
        sweep = read_sweep(args.file)
    except DocumentError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.out or (Path(sweep.out) if sweep.out else None)
    if out is None:
        print("error: --out: required (or `out:` in the sweep file)", file=sys.stderr)
        return 2
    executor = getattr(args, "executor", None)
    if executor is not None:
        sweep = sweep.model_copy(update={"executor": executor})
    return run_sweep(sweep, out, cfg, ours)

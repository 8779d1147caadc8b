"""`home-emergency sweep`: a grid of benchmark runs, and the Dask executor matching the pool."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import pytest

from robot_app.cli import main as cli_main
from robot_app.config import load_config
from robot_app.launch import run_episode
from sim_backend.bench import runner, sweep
from sim_backend.metrics import EpisodeResult


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _stable(rs: list[EpisodeResult]) -> list[EpisodeResult]:
    return sorted((replace(r, wall_s=0.0) for r in rs), key=lambda r: (r.agent, r.episode_id))


def test_sweep_runs_every_cell_once_into_one_table(tmp_path: Path) -> None:
    f = _write(
        tmp_path / "s.yaml",
        "workers: 1\nepisodes: {generate: 2, seed: 0}\n"
        "grid:\n  - {heatmap_sigma: [0.05, 1.0], agents: [df]}\n"
        "  - {heatmap_sigma: [1.0], agents: [df, oracle]}\n",
    )
    out = tmp_path / "out"
    args = argparse.Namespace(file=f, out=out)
    assert sweep.main(args, load_config(None)) == 0
    rows = json.loads((out / "sweep.json").read_text())
    assert [(r["heatmap_sigma"], r["agent"]) for r in rows] == [
        (0.05, "df"),
        (1.0, "df"),
        (1.0, "oracle"),
    ]
    table = (out / "sweep.md").read_text().splitlines()
    assert table[0].startswith("| agent | inference | seed | heatmap σ |") and len(table) == 5
    assert (out / "sweep.png").stat().st_size > 0
    # The heatmap noise really differs between the two episode sets.
    a = (out / "episodes/seed0-sigma0.05/benchmark_episodes.jsonl").read_text()
    b = (out / "episodes/seed0-sigma1/benchmark_episodes.jsonl").read_text()
    assert a != b
    # A rerun resumes: every pair is already done.
    assert sweep.main(args, load_config(None)) == 0
    done = json.loads((out / "seed0-sigma1-baselines/results.json").read_text())
    assert done["_run"]["pairs_run"] == 0


def test_pairs_on_identical_episodes_are_copied_not_rerun(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The periodic-falls set differs from the plain one in its fall positives only;
    the other pairs are copied, and the cell's results are what a fresh run gives."""
    both = _write(
        tmp_path / "both.yaml",
        "workers: 1\nepisodes: {generate: 4, seed: 0}\n"
        "grid:\n  - {agents: [df]}\n  - {periodic_falls: [true], agents: [df]}\n",
    )
    alone = _write(
        tmp_path / "alone.yaml",
        "workers: 1\nepisodes: {generate: 4, seed: 0}\n"
        "grid:\n  - {periodic_falls: [true], agents: [df]}\n",
    )
    cfg = load_config(None)
    assert sweep.main(argparse.Namespace(file=both, out=tmp_path / "a"), cfg) == 0
    assert "3 pairs on identical episodes copied" in capsys.readouterr().err
    assert sweep.main(argparse.Namespace(file=alone, out=tmp_path / "b"), cfg) == 0
    cell = "seed0-sigma0.05-periodic-baselines"
    reused = _stable(runner.read_results(tmp_path / "a" / cell / runner.RESULTS_FILE))
    fresh = _stable(runner.read_results(tmp_path / "b" / cell / runner.RESULTS_FILE))
    assert reused == fresh and len(fresh) == 4


def test_bad_sweep_file_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = _write(tmp_path / "s.yaml", "episodes: {generate: 2}\ngrid: {agnets: [df]}\n")
    assert cli_main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "grid[0].agnets: unknown key" in err[0]
    f = _write(tmp_path / "t.yaml", "episodes: {generate: 2}\ngrid: {agents: [ppo2]}\n")
    assert cli_main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "unknown agent(s) ppo2" in capsys.readouterr().err


def test_unknown_executor_is_a_user_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = argparse.ArgumentParser()
    runner.add_arguments(p)
    args = p.parse_args(["--generate", "1", "--out", str(tmp_path), "--executor", "ray://x"])
    assert runner.main(args, load_config(None)) == 2
    assert "--executor" in capsys.readouterr().err


def test_the_command_line_executor_overrides_the_sweep_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = _write(
        tmp_path / "s.yaml",
        "executor: local\nepisodes: {generate: 1}\ngrid: {agents: [random]}\n",
    )
    argv = ["sweep", str(f), "--out", str(tmp_path / "o"), "--executor", "ray://x"]
    assert cli_main(argv) == 2
    assert "--executor" in capsys.readouterr().err


@pytest.mark.slow
def test_dask_cluster_on_loopback_gives_the_local_results(tmp_path: Path) -> None:
    p = argparse.ArgumentParser()
    runner.add_arguments(p)
    cfg = load_config(None)
    local = tmp_path / "local"
    # ours too: a Dask task runs in a worker thread, where py_trees cannot set signals.
    base = ["--agents", "ours,df,random", "--workers", "1"]
    args = p.parse_args(["--generate", "3", "--out", str(local), *base])
    assert runner.main(args, cfg, ours=run_episode) == 0
    eps = str(local / runner.GENERATED_FILE)
    dask = tmp_path / "dask"
    argv = ["--episodes", eps, "--out", str(dask), "--agents", "ours,df,random", "--workers", "2"]
    assert (
        runner.main(p.parse_args([*argv, "--executor", "dask-local"]), cfg, ours=run_episode) == 0
    )
    a = _stable(runner.read_results(local / runner.RESULTS_FILE))
    b = _stable(runner.read_results(dask / runner.RESULTS_FILE))
    assert a == b and len(a) == 9


def test_unreadable_sweep_file_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "s.yaml"
    f.write_bytes(b"episodes: {generate: \xff}\n")
    assert cli_main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert cli_main(["sweep", str(tmp_path / "missing.yaml"), "--out", str(tmp_path)]) == 2
    assert "missing.yaml" in capsys.readouterr().err

"""The benchmark command end to end: output files, results structure, resuming, determinism."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import pytest

from robot_app.config import load_config
from robot_app.launch import run_episode
from sim_backend.bench import runner as bench
from sim_backend.metrics import EpisodeResult


def _args(out: Path, **kw: object) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    argv = ["--out", str(out)]
    for k, v in kw.items():
        argv += [f"--{k}", str(v)]
    return p.parse_args(argv)


def _stable(rs: list[EpisodeResult]) -> list[EpisodeResult]:
    return sorted((replace(r, wall_s=0.0) for r in rs), key=lambda r: (r.agent, r.episode_id))


def test_baselines_bench_writes_every_output_and_resumes(tmp_path: Path) -> None:
    cfg = load_config(None)
    out = tmp_path / "run"
    rc = bench.main(
        _args(
            out,
            generate=4,
            agents="df,sweep,random,oracle",
            workers=2,
            trajectory="home_000-falls-pos-0000",
        ),
        cfg,
    )
    assert rc == 0
    for name in (
        "episodes.jsonl",
        "results.json",
        "results.csv",
        "results.md",
        "metrics.png",
        "outcomes.png",
        "benchmark_episodes.jsonl",
        "trajectory_home_000-falls-pos-0000_df.png",
    ):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "results.json").read_text())
    for agent in ("df", "sweep", "random", "oracle"):
        for cls in ("falls", "fires", "all"):
            block = summary[agent][cls]
            for key in ("sr", "spl", "edfnr", "edfpr", "n", "collisions", "mean_steps", "sr_ci"):
                assert key in block, (agent, cls, key)
        assert summary[agent]["all"]["n"] == 4
        assert summary[agent]["all"]["collisions"] == 0
        assert summary[agent]["episodes_per_minute"] > 0
    assert "| oracle |" in (out / "results.md").read_text()
    first = bench.read_results(out / "episodes.jsonl")
    assert len(first) == 16

    # A rerun skips every pair already done.
    assert (
        bench.main(
            _args(
                out,
                episodes=out / "benchmark_episodes.jsonl",
                agents="df,sweep,random,oracle",
                workers=1,
            ),
            cfg,
        )
        == 0
    )
    assert json.loads((out / "results.json").read_text())["_run"]["pairs_run"] == 0
    assert len(bench.read_results(out / "episodes.jsonl")) == 16

    # The same episodes in a fresh directory give the same results.
    again = tmp_path / "again"
    assert (
        bench.main(
            _args(
                again,
                episodes=out / "benchmark_episodes.jsonl",
                agents="df,sweep,random,oracle",
                workers=1,
            ),
            cfg,
        )
        == 0
    )
    assert _stable(bench.read_results(again / "episodes.jsonl")) == _stable(first)


def test_a_stuck_pair_is_recorded_with_its_stack_and_the_run_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sim_backend.agents as agents

    real = agents.run_baseline

    def stuck_df(name: str, *a: object, **kw: object) -> object:
        if name == "df":
            while True:  # a loop that never spends a step
                pass
        return real(name, *a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(agents, "run_baseline", stuck_df)
    monkeypatch.setattr(bench, "PAIR_LIMIT_S", 10.0)
    out = tmp_path / "stuck"
    rc = bench.main(_args(out, generate=1, agents="df,random", workers=1), load_config(None))
    assert rc == 1  # errors are reported in the exit status
    docs = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    errors = [d for d in docs if "error" in d]
    assert len(errors) == 1 and errors[0]["agent"] == "df"
    assert "PairTimeout" in errors[0]["error"] and "stuck_df" in errors[0]["stack"]
    assert [d["agent"] for d in docs if "error" not in d] == ["random"]


def test_a_stuck_pair_in_a_task_thread_is_stopped_too(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Dask runs pairs in a worker's task thread, where no signal can be set: the
    limit must still stop the pair and record it."""
    import threading

    import sim_backend.agents as agents

    def stuck(name: str, *a: object, **kw: object) -> object:
        while True:
            pass

    out = tmp_path / "gen"
    assert bench.main(_args(out, generate=1, agents="random", workers=1), load_config(None)) == 0
    doc = json.loads((out / bench.GENERATED_FILE).read_text().splitlines()[0])
    scene = str((out / bench.GENERATED_FILE).parent / doc["scene"])
    monkeypatch.setattr(agents, "run_baseline", stuck)
    monkeypatch.setattr(bench, "PAIR_LIMIT_S", 2.0)
    bench._init_worker(load_config(None), None)
    got: list[dict[str, object]] = []
    worker = threading.Thread(target=lambda: got.append(bench._pair("df", doc, scene)))
    worker.start()
    worker.join(30.0)
    assert not worker.is_alive()
    assert "PairTimeout: pair ran past 2 s" in str(got[0]["error"])
    assert "in stuck" in str(got[0]["stack"])


def test_bad_episode_file_names_the_line_and_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format": "homeemergency-episode", "version": 1, "id": "x"}\n')
    rc = bench.main(_args(tmp_path / "o", episodes=bad, agents="df", workers=1), load_config(None))
    assert rc == 2
    err = capsys.readouterr().err
    assert "bad.jsonl:1" in err and "scene" in err
    rc = bench.main(
        _args(tmp_path / "o", episodes=tmp_path / "missing.jsonl", agents="df"), load_config(None)
    )
    assert rc == 2 and "cannot read" in capsys.readouterr().err


def test_a_number_of_views_means_the_count_rule(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = load_config(None)
    assert cfg.tree.confirm_mode == "sequential"  # the shipped default, for every agent
    out = tmp_path / "c1"
    assert bench.main(_args(out, generate=1, agents="oracle", workers=1, limit=2), cfg) == 0
    run = json.loads((out / "results.json").read_text(encoding="utf-8"))["_run"]
    assert run["confirm_mode"] == "sequential"
    args = _args(out, episodes=out / "benchmark_episodes.jsonl", agents="oracle", workers=1)
    args.confirm_views, args.limit, args.out = 1, 2, tmp_path / "first-yes"
    assert bench.main(args, cfg) == 0
    run = json.loads((tmp_path / "first-yes" / "results.json").read_text(encoding="utf-8"))
    assert (run["_run"]["confirm_mode"], run["_run"]["confirm_views"]) == ("count", 1)
    args.confirm_mode, args.out = "sequential", tmp_path / "both"
    assert bench.main(args, cfg) == 2
    assert "--confirm-views: applies to --confirm-mode count only" in capsys.readouterr().err
    # The headline ratios need ours, df and the oracle on the same episodes.
    targets = argparse.Namespace(targets=[out, tmp_path / "first-yes"])
    assert bench.main(targets, cfg) == 2
    assert "no results for agent 'ours'" in capsys.readouterr().err


def test_unknown_agent_is_a_user_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = bench.main(_args(tmp_path / "o", generate=1, agents="df,a2c"), load_config(None))
    assert rc == 2 and "--agents" in capsys.readouterr().err


@pytest.mark.slow
def test_ours_runs_in_the_bench(tmp_path: Path) -> None:
    cfg = load_config(None)
    out = tmp_path / "ours"
    assert (
        bench.main(_args(out, generate=2, agents="ours,oracle", workers=2), cfg, ours=run_episode)
        == 0
    )
    summary = json.loads((out / "results.json").read_text())
    assert summary["ours"]["all"]["n"] == 2
    rs = [r for r in bench.read_results(out / "episodes.jsonl") if r.agent == "ours"]
    assert len(rs) == 2 and all(
        r.outcome in ("alert", "all_clear", "budget_exhausted", "failed") for r in rs
    )
    assert all(r.steps > 0 for r in rs)
    # The same episodes with another inference preset, and the two runs side by side.
    cov = tmp_path / "coverage"
    args = _args(cov, episodes=out / "benchmark_episodes.jsonl", agents="ours", workers=1)
    args.inference = "coverage"
    assert bench.main(args, cfg, ours=run_episode) == 0
    table = bench.compare_table([out, cov])
    rows = table.splitlines()
    assert rows[0].startswith("| inference | n |") and "steps to alert" in rows[0]
    assert rows[2].startswith("| default | 2 |") and rows[3].startswith("| coverage | 2 |")


def test_compare_names_a_directory_without_results(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    args = p.parse_args(["--out", str(tmp_path), "--compare", str(tmp_path / "nothing")])
    assert bench.main(args, load_config(None)) == 2
    err = capsys.readouterr().err
    assert "nothing/results.json" in err and "cannot read" in err

"""Pictures and files a user opens: the tree drawing, per-episode benchmark recordings."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from robot_app.config import load_config
from robot_app.demo import demo_episode, example_scene_path, search_order_note, visit_order
from robot_app.recording import RecordingRunner, read_recording
from sim_backend.bench.runner import run_pair
from sim_backend.scene import load_scene
from sim_backend.world import SimSettings

CLI = [sys.executable, "-m", "robot_app.cli"]


@pytest.mark.parametrize("suffix, magic", [(".svg", b"<?xml"), (".png", b"\x89PNG")])
def test_tree_render_draws_the_tree(tmp_path: Path, suffix: str, magic: bytes) -> None:
    if shutil.which("dot") is None:
        pytest.skip("Graphviz is not installed (make test installs it)")
    out = tmp_path / f"tree{suffix}"
    subprocess.run([*CLI, "tree", "--render", str(out)], check=True, capture_output=True)
    data = out.read_bytes()
    assert data.startswith(magic)
    if suffix == ".svg":
        assert b"Search next room" in data and b"Confirm candidate" in data


def test_tree_render_refuses_other_formats(tmp_path: Path) -> None:
    proc = subprocess.run(
        [*CLI, "tree", "--render", str(tmp_path / "tree.gif")], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("home-emergency: error: --render")


def test_bench_records_only_the_chosen_episodes(
    tmp_path: Path, demo_recording: tuple[Path, object]
) -> None:
    _, live = demo_recording
    scene = load_scene(example_scene_path())
    chosen, other = demo_episode(), demo_episode(positive=False)
    runner = RecordingRunner(tmp_path, f"{chosen.id},not-in-this-run")
    run = runner(scene, chosen, load_config())
    # As the benchmark calls it: with its simulator settings.
    result, _ = run_pair("ours", scene, other, load_config(), ours=runner, sim=SimSettings())
    assert not result.reported  # the dropped box: no alert
    assert [p.name for p in tmp_path.glob("*.mcap")] == [f"{chosen.id}.mcap"]
    _, messages = read_recording(tmp_path / f"{chosen.id}.mcap")
    assert [m.topic for m in messages if m.topic == "tree/outcome"] == ["tree/outcome"]
    assert run.outcome is not None and run.outcome.outcome == "alert"
    # The demo's search order, and why it is not the order of P(room | sound).
    assert visit_order(run) == ["living_room", "hallway", "office"]
    note = search_order_note(run, load_config())
    assert note.startswith("Searched living_room → hallway → office, not in P order (office")


def _results(sr: float) -> dict[str, object]:
    cls = {
        "n": 20,
        **{m: v for m, v in (("sr", sr), ("spl", 0.7), ("edfnr", 0.2), ("edfpr", 0.05))},
        **{f"{m}_ci": [0.1, 0.9] for m in ("sr", "spl", "edfnr", "edfpr")},
    }
    empty = {"n": 0, **{m: float("nan") for m in ("sr", "spl", "edfnr", "edfpr")}}
    return {"ours": {"falls": cls, "fires": empty, "all": {"n": 20}}}


def test_bench_compare_draws_a_forest_plot(tmp_path: Path) -> None:
    import json

    runs = []
    for name, sr in (("paper", 0.8), ("default", 0.9)):
        d = tmp_path / name
        d.mkdir()
        doc = {**_results(sr), "_run": {"inference": name}}
        (d / "results.json").write_text(json.dumps(doc))
        runs.append(str(d))
    out = tmp_path / "cmp"
    proc = subprocess.run(
        [*CLI, "bench", "--compare", *runs, "--out", str(out)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert "| paper | 20 | 0.80" in proc.stdout
    assert (out / "compare.png").read_bytes()[:4] == b"\x89PNG"


def test_bench_chart_separates_higher_from_lower_is_better(tmp_path: Path) -> None:
    from sim_backend.bench.runner import HIGHER_IS_BETTER, LOWER_IS_BETTER, plot_metrics

    assert {m for m, _ in HIGHER_IS_BETTER} == {"sr", "spl"}
    assert {m for m, _ in LOWER_IS_BETTER} == {"edfnr", "edfpr"}
    summary = _results(0.9)
    plot_metrics(summary, ["ours"], tmp_path / "metrics.png")
    assert (tmp_path / "metrics.png").read_bytes()[:4] == b"\x89PNG"

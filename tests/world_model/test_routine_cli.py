"""``home-emergency routine show`` on a scripted routine database."""

from __future__ import annotations

import argparse
from datetime import UTC, datetime
from pathlib import Path

import pytest

from robot_app import routine_cli
from robot_app.config import AppConfig
from sim_backend.raster import rasterize
from sim_backend.scene import Scene
from world_model.pdsg import SceneGraph
from world_model.places import PlacesGraph
from world_model.routine import RoutineModel, RoutineSettings

EXAMPLE_HOME = Path(__file__).resolve().parents[2] / "sim_backend" / "homes" / "example_home.json"
UTC_CFG = {"routine": {"timezone": "UTC"}}


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    routine_cli.add_arguments(parser)
    return parser.parse_args(list(argv))


def cfg_for(state: Path) -> AppConfig:
    return AppConfig.model_validate({"robot": {"state_dir": str(state)}, **UTC_CFG})


def scripted_db(path: Path, rooms: tuple[str, ...]) -> None:
    """A week of breakfasts in the kitchen at 08:00 and evenings in the office at 20:00."""
    with RoutineModel(path, rooms, None, RoutineSettings(timezone="UTC")) as model:
        for day in range(1, 8):
            for _ in range(5):
                model.record_sighting(
                    datetime(2026, 3, day, 8, 0, tzinfo=UTC).timestamp(), "kitchen"
                )
                model.record_sighting(
                    datetime(2026, 3, day, 20, 0, tzinfo=UTC).timestamp(), "office"
                )


def starred(table: str, hour: int) -> str:
    """The room starred as most likely in ``hour``'s row of the table."""
    lines = table.splitlines()
    header = lines[0].split()[1:]
    row = next(line for line in lines if line.startswith(f"{hour:02d}:00"))
    cells = row.split()[1:]
    return header[next(i for i, c in enumerate(cells) if c.endswith("*"))]


def test_show_prints_the_learned_table_and_writes_the_plot(
    tmp_path: Path, example_scene: Scene, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "routine.sqlite"
    scripted_db(db, example_scene.room_ids)
    plot = tmp_path / "routine.png"
    args = parse("show", "--db", str(db), "--rooms", str(EXAMPLE_HOME), "--plot", str(plot))
    assert routine_cli.main(args, cfg_for(tmp_path)) == 0
    out = capsys.readouterr().out
    assert "(70 sightings learned" in out
    assert starred(out, 8) == "kitchen"
    assert starred(out, 20) == "office"
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rooms_and_prior_default_to_the_pdsg_in_the_state_dir(
    tmp_path: Path, example_scene: Scene, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = rasterize(example_scene, 0.1)
    places = PlacesGraph.build(grid, 0.25)
    heat = {r: (0.94 if r == "bathroom" else 0.01) for r in example_scene.room_ids}
    SceneGraph.build(grid, places, {}, [], heat).save(tmp_path / "pdsg.json")
    with RoutineModel(tmp_path / "routine.sqlite", example_scene.room_ids):
        pass  # an empty database: the table is the P-DSG's prior
    assert routine_cli.main(parse("show"), cfg_for(tmp_path)) == 0
    out = capsys.readouterr().out
    assert "(0 sightings learned" in out
    assert all(starred(out, h) == "bathroom" for h in (3, 12, 21))


def test_a_missing_database_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "nothing.sqlite"
    code = routine_cli.main(
        parse("show", "--db", str(db), "--rooms", str(EXAMPLE_HOME)), cfg_for(tmp_path)
    )
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and str(db) in err
    assert not db.exists()  # showing never creates a database


def test_a_corrupt_database_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "routine.sqlite"
    db.write_bytes(b"this is not sqlite at all" * 100)
    code = routine_cli.main(
        parse("show", "--db", str(db), "--rooms", str(EXAMPLE_HOME)), cfg_for(tmp_path)
    )
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "routine database" in err


def test_a_bad_rooms_file_is_one_line_and_exit_2(
    tmp_path: Path, example_scene: Scene, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "routine.sqlite"
    scripted_db(db, example_scene.room_ids)
    rooms = tmp_path / "rooms.json"
    rooms.write_text('{"format": "not-a-graph"}', encoding="utf-8")
    assert (
        routine_cli.main(parse("show", "--db", str(db), "--rooms", str(rooms)), cfg_for(tmp_path))
        == 2
    )
    assert "rooms.json" in capsys.readouterr().err
    # No P-DSG in the state dir and no --rooms: say what to do.
    assert routine_cli.main(parse("show", "--db", str(db)), cfg_for(tmp_path)) == 2
    assert "--rooms" in capsys.readouterr().err

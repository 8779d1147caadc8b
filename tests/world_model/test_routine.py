"""The routine model: prior heatmap plus learned sightings, short-term checks, persistence."""

from __future__ import annotations

from datetime import UTC as TZ_UTC
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from world_model.routine import RoutineError, RoutineModel, RoutineSettings

ROOMS = ("kitchen", "bedroom", "living_room", "bathroom")
UTC = RoutineSettings(timezone="UTC")


def at(day: int, hour: int, minute: int = 0) -> float:
    return datetime(2026, 3, 2, hour, minute, tzinfo=TZ_UTC).timestamp() + day * 86400.0


def night_heavy_prior() -> dict[int, dict[str, float]]:
    """Bedroom at night, spread out by day (a heatmap as the benchmark gives it)."""
    out = {}
    for h in range(24):
        if h < 7 or h >= 23:
            out[h] = {"kitchen": 0.05, "bedroom": 0.85, "living_room": 0.05, "bathroom": 0.05}
        else:
            out[h] = {"kitchen": 0.25, "bedroom": 0.15, "living_room": 0.45, "bathroom": 0.15}
    return out


def test_a_week_of_dinners_moves_the_evening_not_the_night(tmp_path: Path) -> None:
    model = RoutineModel(tmp_path / "r.db", ROOMS, night_heavy_prior(), UTC)
    before_18 = model.p_agent(18)
    before_03 = model.p_agent(3)
    for day in range(7):
        model.record_sighting(at(day, 18, 5), "kitchen")
    after_18 = model.p_agent(18)
    after_03 = model.p_agent(3)
    assert after_18["kitchen"] > before_18["kitchen"] + 0.1
    assert max(after_18, key=after_18.__getitem__) == "kitchen"
    assert max(after_03, key=after_03.__getitem__) == "bedroom"
    assert after_03["bedroom"] == pytest.approx(before_03["bedroom"], abs=1e-3)
    # Smoothing: the hour before dinner learns something too, less than 18:00 itself.
    assert before_18["kitchen"] < model.p_agent(17)["kitchen"] < after_18["kitchen"]
    for h in (0, 9.5, 18, 23.9):
        assert sum(model.p_agent(h).values()) == pytest.approx(1.0)


def test_flat_prior_applies_to_every_hour(tmp_path: Path) -> None:
    prior = {"kitchen": 0.1, "bedroom": 0.2, "living_room": 0.6, "bathroom": 0.1}
    model = RoutineModel(tmp_path / "r.db", ROOMS, prior, UTC)
    hm = model.heatmap()
    assert hm.shape == (24, len(ROOMS))
    assert np.allclose(hm, hm[0])
    assert np.argmax(hm[0]) == ROOMS.index("living_room")


def test_checked_empty_lowers_now_and_recovers_later(tmp_path: Path) -> None:
    model = RoutineModel(tmp_path / "r.db", ROOMS, night_heavy_prior(), UTC)
    t = at(0, 18)
    base = model.p_agent(18, now=t)["living_room"]
    model.record_checked_empty(t, "living_room")
    just_after = model.p_agent(18, now=t + 30)["living_room"]
    later = model.p_agent(18, now=t + 20 * 60)["living_room"]
    much_later = model.p_agent(18, now=t + 3 * 3600)["living_room"]
    assert just_after < 0.25 * base
    assert just_after < later < much_later
    assert much_later == pytest.approx(base, rel=1e-3)
    # The check does not touch the long-term heatmap.
    assert model.p_agent(18)["living_room"] == pytest.approx(base)
    # Seeing the person there after the check cancels the reduction.
    model.record_sighting(t + 60, "living_room")
    assert model.p_agent(18, now=t + 90)["living_room"] >= base


def test_database_survives_reopen(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "routine.db"
    with RoutineModel(path, ROOMS, night_heavy_prior(), UTC) as model:
        for day in range(5):
            model.record_sighting(at(day, 12), "bathroom")
        learned = model.heatmap()
    with RoutineModel(path, ROOMS, night_heavy_prior(), UTC) as again:
        assert again.sightings() == 5
        assert np.allclose(again.heatmap(), learned)
        mode = again._db.execute("PRAGMA journal_mode").fetchone()[0]
        assert mode == "wal"


def test_corrupt_database_gives_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "routine.db"
    path.write_bytes(b"this is not an sqlite database, just some bytes" * 100)
    with pytest.raises(RoutineError, match=r"routine\.db.*not a usable routine database"):
        RoutineModel(path, ROOMS, None, UTC)


def test_bad_inputs_name_the_field(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown rooms"):
        RoutineModel(tmp_path / "a.db", ROOMS, {"garage": 1.0}, UTC)
    model = RoutineModel(tmp_path / "b.db", ROOMS, None, UTC)
    with pytest.raises(ValueError, match="room"):
        model.record_sighting(at(0, 1), "garage")
    with pytest.raises(ValueError, match="hour"):
        model.p_agent(25)
    with pytest.raises(ValueError, match="checked_factor"):
        RoutineSettings(checked_factor=1.5)
    with pytest.raises(ValueError, match="timezone"):
        RoutineSettings(timezone="Mars/Olympus")


def test_table_and_plot(tmp_path: Path) -> None:
    model = RoutineModel(tmp_path / "r.db", ROOMS, night_heavy_prior(), UTC)
    text = model.table()
    lines = text.splitlines()
    assert lines[0].split()[1:] == list(ROOMS)
    assert lines[2 + 3].startswith("03:00")
    assert "*" in lines[2 + 3].split()[1 + ROOMS.index("bedroom")]
    out = tmp_path / "heat.png"
    model.plot(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_forgetting_lets_a_new_routine_win(tmp_path: Path) -> None:
    # Eight weeks of dinners in the kitchen, then one week of dinners in the living room.
    def fill(model: RoutineModel) -> None:
        for day in range(56):
            model.record_sighting(at(day, 18), "kitchen")
        for day in range(56, 63):
            model.record_sighting(at(day, 18), "living_room")

    keep = RoutineModel(tmp_path / "keep.db", ROOMS, None, UTC)
    fill(keep)
    assert max(keep.p_agent(18), key=keep.p_agent(18).__getitem__) == "kitchen"
    forget_settings = RoutineSettings(timezone="UTC", half_life_days=3.0)
    forget = RoutineModel(tmp_path / "forget.db", ROOMS, None, forget_settings)
    fill(forget)
    p = forget.p_agent(18)
    assert max(p, key=p.__getitem__) == "living_room"
    # Reopening replays the sightings in time order: same answer.
    again = RoutineModel(tmp_path / "forget.db", ROOMS, None, forget_settings)
    assert again.p_agent(18) == pytest.approx(p)

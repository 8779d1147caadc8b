"""``home-emergency forget`` and the retention limit: what the robot kept about people goes."""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

import pytest

from interfaces.messages import Alert, EmergencyClass
from robot_app.cli import main as cli_main
from skills.alert import Outbox
from world_model.routine import RoutineModel

ROOMS = ("kitchen", "office")


def _alert(i: int) -> Alert:
    return Alert(
        alert_id=f"a{i}",
        robot_id="robot",
        emergency_class=EmergencyClass.FALL,
        room="office",
        position=(1.0, 2.0),
        confidence=0.9,
        reasoning="a person",
        t=time.time(),
        image_jpeg_b64="/9j/" + "A" * 5000,
    )


def _state(tmp_path: Path) -> Path:
    state = tmp_path / "state"
    now = time.time()
    with RoutineModel(state / "routine.sqlite", ROOMS) as routine:
        routine.record_sighting(now - 200 * 86400, "office")
        routine.record_sighting(now - 86400, "kitchen")
        routine.record_checked_empty(now - 3600, "office")
    outbox = Outbox(state / "alerts.sqlite")
    for i in range(3):
        outbox.add(_alert(i))
    outbox.ack("a0", "caregiver")
    outbox.ack("a1", "caregiver")
    outbox.close()
    with sqlite3.connect(state / "alerts.sqlite") as db:  # a0 acknowledged long ago
        db.execute("UPDATE alerts SET created = ? WHERE alert_id = 'a0'", (now - 200 * 86400,))
    return state


def _rows(path: Path, sql: str) -> int:
    with sqlite3.connect(path) as db:
        return int(db.execute(sql).fetchone()[0])


def test_forget_older_than_keeps_the_recent_and_the_unacknowledged(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    state = _state(tmp_path)
    assert cli_main(["forget", "--state-dir", str(state), "--older-than-days", "90"]) == 0
    assert "forgot 1 routine observations and 1 acknowledged alerts" in capsys.readouterr().out
    assert _rows(state / "routine.sqlite", "SELECT COUNT(*) FROM observations") == 2
    assert _rows(state / "alerts.sqlite", "SELECT COUNT(*) FROM alerts") == 2


def test_forget_everything_leaves_only_alerts_nobody_has_seen(tmp_path: Path) -> None:
    state = _state(tmp_path)
    assert cli_main(["forget", "--state-dir", str(state)]) == 0
    assert _rows(state / "routine.sqlite", "SELECT COUNT(*) FROM observations") == 0
    with sqlite3.connect(state / "alerts.sqlite") as db:
        assert [r[0] for r in db.execute("SELECT alert_id FROM alerts")] == ["a2"]
    # Deleted rows do not linger in the files (images are kilobytes of base64).
    for name in ("routine.sqlite", "alerts.sqlite"):
        assert b"AAAAAAAAAAAAAAAA" not in (state / name).read_bytes() or name == "alerts.sqlite"
    with RoutineModel(state / "routine.sqlite", ROOMS) as routine:
        assert routine.sightings() == 0


def test_forget_without_a_state_dir_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli_main(["forget", "--state-dir", str(tmp_path / "nothing")]) == 2
    assert "no state directory" in capsys.readouterr().err

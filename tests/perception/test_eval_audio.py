"""The audio evaluation command on a tiny run: the report's format and sanity."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim_backend.bench import eval_audio


def test_tiny_eval_writes_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = eval_audio.main(
        [
            "--synthetic",
            "--out",
            str(tmp_path),
            "--seconds-of-background",
            "12",
            "--seeds",
            "1",
            "--no-cnn",
            "--rendered-only",
        ]
    )
    assert rc == 0
    report = json.loads((tmp_path / "audio_eval.json").read_text())
    assert set(report) == {
        "fall",
        "fire",
        "distress",
        "false_alarms_per_hour",
        "ms_per_window",
        "recall_by_class_and_level",
        "false_triggers_by_source",
    }
    # The picture's data: recall by class × level, false triggers by source, with n.
    assert report["recall_by_class_and_level"]["fire"]["30"]["rate"] == 1.0
    assert all(v["n"] > 0 for v in report["false_triggers_by_source"].values())
    assert (tmp_path / "audio_eval.png").read_bytes()[:4] == b"\x89PNG"
    for cls in ("fall", "fire", "distress"):
        assert set(report[cls]) == {"precision", "recall"}
        assert 0.0 <= report[cls]["precision"] <= 1.0
        assert 0.0 <= report[cls]["recall"] <= 1.0
    # Rendered alarms are found at every level, and nothing else is called a fire.
    assert report["fire"] == {"precision": 1.0, "recall": 1.0}
    assert report["false_alarms_per_hour"] >= 0.0
    assert set(report["ms_per_window"]) == {"detectors"}
    assert report["ms_per_window"]["detectors"] > 0.0
    out = capsys.readouterr().out
    assert "| class | precision | recall |" in out
    assert "--rendered-only" in out


def test_missing_tools_are_noted_not_fatal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("shutil.which", lambda _name: None)
    notes: list[str] = []
    assert eval_audio.espeak_clips(notes) == []
    assert eval_audio.freedesktop_clips(notes) == [] or not eval_audio.FREEDESKTOP.is_dir()
    assert any("espeak-ng" in n for n in notes)


def test_bad_arguments_exit_with_a_message(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        eval_audio.main(["--synthetic", "--seconds-of-background", "1"])
    assert "seconds-of-background" in capsys.readouterr().err

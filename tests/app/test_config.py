"""Configuration: a bad value stops the program at start, naming file, key and expectation."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from robot_app.config import ConfigError, load_config


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "robot.yaml"
    p.write_text(text)
    return p


def test_shipped_config_loads() -> None:
    cfg = load_config()
    assert cfg.tree.leg_steps == 12
    assert cfg.inference.preset == "default"
    assert cfg.verify.backend == "sim"


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "tree:\n  leg_steps: twelve\n",
            "robot.yaml: tree.leg_steps: expected an integer, got 'twelve'",
        ),
        ("tree:\n  leg_stepz: 3\n", "robot.yaml: tree.leg_stepz: unknown key (expected one of"),
        ("robot:\n  radius: 3.0\n", "robot.yaml: robot.radius: expected 0.05–1.0 m, got 3.0"),
        (
            "verify:\n  backend: magic\n",
            "robot.yaml: verify.backend: expected one of 'sim', 'vlm', got 'magic'",
        ),
        ("inference:\n  preset: clever\n", "inference preset 'clever' is unknown"),
        ("tree: [1, 2]\n", "robot.yaml: tree: expected a mapping"),
        ("tree:\n  leg_steps: 3\n bad-indent\n", "robot.yaml: not valid YAML"),
    ],
)
def test_bad_values_are_named(tmp_path: Path, text: str, expected: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(_write(tmp_path, text))
    assert expected in str(err.value)


def test_override_reaches_the_setting() -> None:
    cfg = load_config(overrides={"tree.leg_steps": 5, "inference.preset": "no-direction"})
    assert cfg.tree.leg_steps == 5
    assert cfg.inference.preset == "no-direction"


def test_cli_prints_one_line_and_exits_2(tmp_path: Path) -> None:
    bad = _write(tmp_path, "tree:\n  tick_hz: -1\n")
    proc = subprocess.run(
        [sys.executable, "-m", "robot_app.cli", "tree", "--config", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"home-emergency: error: {bad}: tree.tick_hz: expected > 0, got -1.0"
    ]


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        ({"perceptoin.x": 1}, "--set: perceptoin: unknown key (expected one of: alert,"),
        ({"tree.leg_stepz": 3}, "--set: tree.leg_stepz: unknown key"),
        ({"robot.robot_id": "a/b"}, "--set: robot.robot_id: expected text matching"),
        ({"tree": "fast"}, "--set: tree: expected a mapping, got 'fast'"),
        ({"tree.leg_steps": True}, "--set: tree.leg_steps: expected an integer, got True"),
        ({"tree.tick_hz": float("nan")}, "--set: tree.tick_hz: expected a finite number"),
        ({"navigation.seed": 2**63}, "--set: navigation.seed: expected 0–2147483647, got 92233"),
        ({"perception.classifier.backend": "yamnet"}, "perception.classifier.backend: expected"),
        ({"vlm.base_url": "localhost"}, "--set: vlm.base_url: expected text matching"),
        ({"explore.llm.retries": 99}, "--set: explore.llm.retries: expected 0–10, got 99"),
        ({"triggers.classes.flood": {}}, "--set: triggers.classes.flood: unknown key"),
        ({"routine.timezone": "Mars/Olympus"}, "routine.timezone: unknown time zone"),
        ({"inference.options.step_hit": 2.0}, "inference.options: step_hit: expected 0–1"),
    ],
)
def test_every_section_is_typed_and_overrides_are_checked(
    overrides: dict[str, object], expected: str
) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(overrides=overrides)
    assert expected in str(err.value)


def test_the_file_is_named_before_an_override_is_blamed(tmp_path: Path) -> None:
    bad = _write(tmp_path, "perceptoin: {}\n")
    with pytest.raises(ConfigError, match=r"robot.yaml: perceptoin: unknown key"):
        load_config(bad, {"tree.leg_steps": 3})


def test_sections_reach_their_components() -> None:
    cfg = load_config(
        overrides={
            "perception.direction.method": "gcc_phat",
            "triggers.debounce_s": 2.0,
            "triggers.classes.fires.threshold": 0.3,
            "explore.min_pixels": 3,
        }
    )
    assert cfg.perception.direction.method == "gcc_phat"
    assert cfg.triggers is not None and cfg.triggers.debounce_s == 2.0
    # A class given in part keeps its default labels.
    assert cfg.triggers.classes.fire.labels == (
        "Smoke detector, smoke alarm",
        "Fire alarm",
        "Carbon monoxide detector",
    )
    assert cfg.explore.min_pixels == 3

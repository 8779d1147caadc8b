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

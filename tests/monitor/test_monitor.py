"""``home-emergency monitor``: what a person watching a robot sees, and its errors."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from interfaces.action import ActionClient, ActionServer
from interfaces.files import atomic_write_bytes
from interfaces.keys import Keys
from interfaces.messages import ALERT, AlertGoal, EmergencyClass
from robot_app.config import load_config
from robot_app.demo import demo_episode, example_scene_path
from robot_app.launch import run_episode
from robot_app.monitor import LinePrinter, Monitor
from robot_app.monitor_screen import render_text
from sim_backend.scene import load_scene
from skills.alert import AlertSkill, Outbox

CLI = [sys.executable, "-m", "robot_app.cli"]


def _until(what: str, check: Any, timeout: float = 10.0) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = check()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def test_monitor_follows_a_demo_episode(
    session: zenoh.Session, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    old = os.umask(0o022)
    try:
        monitor = Monitor(session, Keys(), save_images=tmp_path / "images")
        monitor.state.on_entry = LinePrinter(monitor.state, as_json=False)
        run = run_episode(
            load_scene(example_scene_path()), demo_episode(), load_config(), session=session
        )
        _until("the outcome", lambda: monitor.state.outcomes and monitor.state.alerts)
        state = monitor.state
        out = capsys.readouterr().out
        lines = out.splitlines()
        # Every line starts with a wall-clock time, HH:MM:SS.mmm.
        assert all(ln[2] == ":" and ln[8] == "." for ln in lines if not ln.startswith(" "))
        assert sum("heard    'Thump, thud'" in ln for ln in lines) == 1
        assert any("± " in ln and "direction 21°" in ln for ln in lines)  # direction with σ
        assert any("next to search: office" in ln for ln in lines)
        assert any(ln.endswith("cleared  living_room") for ln in lines)
        assert sum(ln[13:22] == "ALERT    " for ln in lines) == 1
        assert run.outcome is not None
        outcome = [ln for ln in lines if " OUTCOME " in ln]
        assert len(outcome) == 1 and "ALERT in the office" in outcome[0]
        # Health and liveliness of every component, tree snapshots, the path.
        assert {"backend", "navigate", "verify", "alert", "world_model"} <= set(state.components)
        assert state.tree is not None and "HomeEmergency" in state.tree.ascii
        assert len(state.path) > 20
        # The alert's image, saved as a JPEG readable as the umask says.
        (view,) = state.alerts.values()
        image = Path(view.image_path)
        assert image.read_bytes()[:2] == b"\xff\xd8"
        assert stat.S_IMODE(image.stat().st_mode) == 0o644
        assert f"image saved to {image}" in out
        screen = render_text(state, 140, 50)
        for part in ("Tree · tick", "Alerts", "ACTIVE", "next to search", "Health", "Timeline"):
            assert part in screen, part
        monitor.close()
    finally:
        os.umask(old)


def test_a_resent_alert_is_shown_once(
    session: zenoh.Session, capsys: pytest.CaptureFixture[str]
) -> None:
    keys = Keys()
    outbox = Outbox(":memory:")
    skill = AlertSkill(session, keys, outbox, resend_s=0.05)
    server = ActionServer(session, keys, ALERT, skill.execute)
    monitor = Monitor(session, keys)  # no --ack: the robot keeps resending
    monitor.state.on_entry = LinePrinter(monitor.state, as_json=False)
    client = ActionClient(session, keys, ALERT)
    try:
        assert client.wait_for_server(2.0)
        goal = AlertGoal(emergency_class=EmergencyClass.FALL, room="office", position=(7.4, 2.6))
        client.wait(client.send(goal, 5.0))
        _until("three copies", lambda: any(v.received >= 3 for v in monitor.state.alerts.values()))
        lines = capsys.readouterr().out.splitlines()
        assert sum(ln[13:22] == "ALERT    " for ln in lines) == 1
        assert "ACTIVE" in render_text(monitor.state)
    finally:
        monitor.close()
        server.close()
        skill.close()
        outbox.close()


def test_atomic_writes_follow_the_umask_and_keep_a_files_mode(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        new = tmp_path / "new.json"
        atomic_write_bytes(new, b"{}")
        assert stat.S_IMODE(new.stat().st_mode) == 0o640
        new.chmod(0o600)  # the user made it private: a rewrite keeps it so
        atomic_write_bytes(new, b"{}")
        assert stat.S_IMODE(new.stat().st_mode) == 0o600
    finally:
        os.umask(old)


def _one_line_error(args: list[str], timeout: float) -> tuple[int, str, float]:
    t0 = time.monotonic()
    proc = subprocess.run(CLI + args, capture_output=True, text=True, timeout=timeout)
    wall = time.monotonic() - t0
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr  # one line, no traceback
    assert lines[0].startswith("home-emergency: error: ")
    return proc.returncode, lines[0], wall


def test_monitor_without_an_endpoint_says_how_to_give_one() -> None:
    code, line, _ = _one_line_error(["monitor"], 30)
    assert code == 2 and "--connect" in line


def test_monitor_with_an_unreachable_endpoint_fails_quickly() -> None:
    from tests.conftest import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    code, line, wall = _one_line_error(["monitor", "--connect", endpoint, "--wait-s", "1"], 30)
    assert code == 1 and endpoint in line and "cannot reach" in line
    assert wall < 10


def test_help_imports_nothing_heavy_and_is_quick() -> None:
    probe = (
        "import sys, contextlib, io\n"
        "from robot_app import cli\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try: cli.main(['--help'])\n"
        "    except SystemExit: pass\n"
        "heavy = {'zenoh', 'numpy', 'scipy', 'matplotlib', 'py_trees', 'torch', 'cv2'}\n"
        "print(sorted(heavy & set(sys.modules)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True
    )
    assert out.stdout.strip() == "[]"
    best = min(_timed([*CLI, "--help"]) for _ in range(3))  # best of three: the machine is shared
    assert best < 1.0, f"--help took {best:.2f} s"


def _timed(cmd: list[str]) -> float:
    t0 = time.monotonic()
    subprocess.run(cmd, capture_output=True, timeout=60, check=True)
    return time.monotonic() - t0


def test_json_lines_carry_the_alert_and_the_outcome(
    session: zenoh.Session, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    monitor = Monitor(session, Keys())
    monitor.state.on_entry = LinePrinter(monitor.state, as_json=True)
    run_episode(load_scene(example_scene_path()), demo_episode(), load_config(), session=session)
    _until("the outcome", lambda: monitor.state.outcomes and monitor.state.alerts)
    monitor.close()
    docs = [json.loads(ln) for ln in capsys.readouterr().out.splitlines()]
    (alert,) = [d for d in docs if d["kind"] == "alert"]
    assert alert["room"] == "office" and alert["emergency_class"] == "fall"
    assert "image_jpeg_b64" not in alert  # the image goes to --save-images, not the log
    (outcome,) = [d for d in docs if d["kind"] == "outcome"]
    assert outcome["outcome"] == "alert" and outcome["rooms_checked"] == ["living_room", "hallway"]

"""Recording a robot to MCAP and replaying it: the same outcome, live or replayed."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from interfaces.keys import Keys
from interfaces.session import ZenohSettings, open_session
from robot_app.config import load_config
from robot_app.demo import demo_episode, example_scene_path
from robot_app.launch import run_episode
from robot_app.monitor import Monitor
from robot_app.recording import Recorder, Replayer, read_recording
from sim_backend.scene import load_scene
from tests.conftest import free_port

CLI = [sys.executable, "-m", "robot_app.cli"]


def _lines(monitor: Monitor, kinds: tuple[str, ...] = ("ALERT", "OUTCOME")) -> list[str]:
    # Without the clock: what happened, not when it was shown.
    return [f"{e.kind} {e.text}" for e in monitor.state.timeline if e.kind in kinds]


def _until(what: str, check: Any, timeout: float = 20.0) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = check()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def test_a_recorded_demo_replays_to_the_same_outcome(tmp_path: Path) -> None:
    out = tmp_path / "demo.mcap"
    with open_session(ZenohSettings()) as session:
        live = Monitor(session, Keys())
        recorder = Recorder(session, Keys(), out)
        run_episode(
            load_scene(example_scene_path()), demo_episode(), load_config(), session=session
        )
        _until("the outcome", lambda: live.state.outcomes)
        recorder.close()
        live.close()
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~_umask()

    with open_session(ZenohSettings()) as session:
        watching = Monitor(session, Keys())
        player = Replayer(session, Keys(), out)
        player.play(speed=0)  # as fast as it goes
        _until("the replayed outcome", lambda: watching.state.outcomes)
        assert _lines(watching) == _lines(live)
        assert len(_lines(live)) == 2
        # The floor plan (backend info) and the components' liveliness came back too.
        _until("the map", lambda: watching.state.info is not None)
        assert set(watching.state.components) == set(live.state.components)
        assert len(watching.state.path) == len(live.state.path)
        player.close()
        watching.close()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_recording_has_json_schemas_for_foxglove(demo_recording: tuple[Path, Any]) -> None:
    from mcap.reader import make_reader

    path, _ = demo_recording
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    topics = {c.topic: c for c in summary.channels.values()}
    for topic in ("alert", "tree/outcome", "tree/snapshot", "world/posterior", "state/pose"):
        assert topic in topics, topic
    assert "backend/info" in topics and "alive/navigate" in topics
    for channel in topics.values():
        assert channel.message_encoding == "json"
        schema = summary.schemas[channel.schema_id]
        assert schema.encoding == "jsonschema"
        doc = json.loads(schema.data)
        assert doc["type"] == "object" or "properties" in doc
    alert_schema = json.loads(summary.schemas[topics["alert"].schema_id].data)
    assert {"room", "emergency_class", "image_jpeg_b64"} <= set(alert_schema["properties"])
    meta, messages = read_recording(path)
    assert meta["robot_id"] == "robot"
    assert [json.loads(m.data)["outcome"] for m in messages if m.topic == "tree/outcome"] == [
        "alert"
    ]


def _spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    fh = open(log, "wb")  # noqa: SIM115 (the child owns it)
    return subprocess.Popen(CLI + args, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def _replay(path: Path, endpoint: str, log: Path, *extra: str) -> subprocess.Popen[bytes]:
    # It waits for its first subscriber before playing: start one watcher per replay.
    args = ["replay", str(path), "--listen", endpoint, "--speed", "4", "--wait-for-monitor", "30"]
    args += list(extra)
    proc = _spawn(args, log)
    _until("the replay to listen", lambda: "serving robot" in log.read_text())
    return proc


def test_replay_into_the_monitor_command(demo_recording: tuple[Path, Any], tmp_path: Path) -> None:
    """`replay` and `monitor --plain` in two processes over loopback TCP."""
    path, run = demo_recording
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    replay = _replay(path, endpoint, tmp_path / "replay.log")
    try:
        monitor = subprocess.run(
            [
                *CLI,
                "monitor",
                "--connect",
                endpoint,
                "--plain",
                "--until-outcome",
                "--seconds",
                "60",
            ]
            + ["--save-images", str(tmp_path / "images")],
            capture_output=True,
            text=True,
            timeout=90,
        )
        assert monitor.returncode == 0, monitor.stderr
        assert "monitor: watching robot 'robot'" in monitor.stderr
        # No CA on this plain TCP link: the alert is shown, flagged, never acknowledged.
        assert "alerts cannot be verified" in monitor.stderr
        lines = monitor.stdout.splitlines()
        outcome = [ln[13:] for ln in lines if " OUTCOME " in ln]
        assert outcome == [
            "OUTCOME  ALERT in the office; rooms checked: "
            f"{', '.join(run.outcome.rooms_checked)}; steps {run.outcome.steps}"
        ]
        alerts = [ln for ln in lines if ln[13:].startswith(("ALERT ", "UNVERIFIED "))]
        assert len(alerts) == 1 and "fall in the office" in alerts[0]
        assert alerts[0][13:].startswith("UNVERIFIED ALERT, not acknowledged: no CA")
        assert len(list((tmp_path / "images").glob("*.jpg"))) == 1
    finally:
        _stop(replay)


def test_record_command_records_a_robot_over_the_network(
    demo_recording: tuple[Path, Any], tmp_path: Path
) -> None:
    path, _ = demo_recording
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    again = tmp_path / "again.mcap"
    replay = _replay(path, endpoint, tmp_path / "replay.log")
    try:
        record = subprocess.run(
            [*CLI, "record", "--connect", endpoint, "--out", str(again), "--until-outcome"]
            + ["--seconds", "60"],
            capture_output=True,
            text=True,
            timeout=90,
        )
        assert record.returncode == 0, record.stderr
        assert f"{again}: robot 'robot'" in record.stdout
        _, original = read_recording(path)
        _, messages = read_recording(again)
        topics = {m.topic for m in messages}
        from robot_app.recording import summary

        assert {"alert", "tree/outcome", "state/pose", "backend/info"} <= topics, (
            record.stdout + summary(path)
        )
        poses = [m.data for m in messages if m.topic == "state/pose"]
        assert poses == [m.data for m in original if m.topic == "state/pose"]
    finally:
        _stop(replay)


def test_the_terminal_view_in_a_real_terminal(
    demo_recording: tuple[Path, Any], tmp_path: Path
) -> None:
    """`monitor` full-screen inside tmux, read back with capture-pane, as a person sees it."""
    import shutil

    if shutil.which("tmux") is None:
        import pytest

        pytest.skip("tmux is not installed (make test installs it)")
    path, _ = demo_recording
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # Up to the outcome: the components' shutdown would push it out of the timeline.
    replay = _replay(path, endpoint, tmp_path / "replay.log", "--until-outcome", "--linger", "30")
    name = f"he-monitor-{os.getpid()}"
    command = " ".join([*CLI, "monitor", "--connect", endpoint, "--seconds", "60"])
    # COLUMNS/LINES inherited from a test runner would override the pane size.
    env = f"env -u COLUMNS -u LINES PYTHONPATH={os.environ.get('PYTHONPATH', '')}"
    # A tmux server of its own (-L): its own window size, nobody else's sessions.
    tmux = ["tmux", "-L", name, "-f", "/dev/null"]
    subprocess.run(
        [*tmux, "new-session", "-d", "-s", name, "-x", "150", "-y", "46"]
        + ["-c", os.getcwd(), f"{env} {command}; sleep 30"],
        check=True,
    )
    try:

        def screen() -> str:
            return subprocess.run(
                [*tmux, "capture-pane", "-t", name, "-p"], capture_output=True, text=True
            ).stdout

        # Waited for together: a frame caught mid-redraw can hold some panels and not
        # others (a suite run once saw the outcome without the room and the "heard" line).
        parts = (
            "Tree · tick",
            "Alerts",
            "UNVERIFIED",
            "next to search",
            "Health",
            "OUTCOME",
            "office",
            "heard",
        )

        def complete() -> str:
            text = screen()  # redrawn a few times a second (and after the resize)
            return text if all(p in text for p in parts) else ""

        try:
            text = _until("the whole view with the outcome", complete)
        except AssertionError as exc:
            raise AssertionError(f"{exc}; the screen:\n{screen()}") from None
        assert "HomeEmergency monitor · robot 'robot'" in text
        assert "office" in text and "heard" in text
    finally:
        subprocess.run([*tmux, "kill-server"], capture_output=True)
        _stop(replay)


def test_a_component_process_prints_one_ready_line(tmp_path: Path) -> None:
    from sim_backend.episode import save_episodes
    from tests.conftest import EXAMPLE_HOME

    episodes = tmp_path / "demo.jsonl"
    save_episodes([demo_episode()], episodes)
    hub = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "backend.log"
    proc = _spawn(
        ["run", "--only", "backend", "--listen", hub, "--scene", str(EXAMPLE_HOME)]
        + ["--episode", str(episodes), "--service"],
        log,
    )
    try:
        _until("the ready line", lambda: "ready" in log.read_text())
        lines = [ln for ln in log.read_text().splitlines() if "ready" in ln]
        assert lines == [f"home-emergency: ready: backend for robot 'robot' on {hub}"]
    finally:
        _stop(proc)


def test_monitor_web_on_a_port_in_use_is_one_line(tmp_path: Path) -> None:
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.run(
            [*CLI, "monitor", "--connect", "tcp/127.0.0.1:1", "--web", f"127.0.0.1:{port}"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line == f"home-emergency: error: --web 127.0.0.1:{port}: cannot listen there (" + (
        "Address already in use)"
    )


def test_a_replayed_alert_keeps_its_signature_attachment(tmp_path: Path) -> None:
    """Signed alerts stay verifiable after a replay: the attachment comes back with it."""
    from interfaces.messages import Alert, EmergencyClass
    from interfaces.session import attachment_bytes, payload_bytes, undeclare

    keys = Keys()
    alert = Alert(
        alert_id="s1",
        robot_id="robot",
        emergency_class=EmergencyClass.FALL,
        room="office",
        position=(1.0, 2.0),
        confidence=0.9,
        reasoning="Yes.",
        t=time.time(),
    )
    out = tmp_path / "signed.mcap"
    with open_session(ZenohSettings()) as session:
        recorder = Recorder(session, keys, out, info=False, liveliness=False)
        session.put(keys.alert, alert.encode(), attachment=b"signature bytes")
        _until("the alert recorded", lambda: recorder.counts.get("alert"))
        recorder.close()
    got: list[tuple[bytes, bytes | None]] = []
    with open_session(ZenohSettings()) as session:
        sub = session.declare_subscriber(
            keys.alert, lambda s: got.append((payload_bytes(s), attachment_bytes(s)))
        )
        player = Replayer(session, keys, out)
        player.play(speed=0)
        _until("the replayed alert", lambda: got)
        player.close()
        undeclare(sub)
    assert got == [(alert.encode(), b"signature bytes")]

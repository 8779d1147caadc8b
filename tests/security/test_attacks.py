"""The issue's attacks, from an independent Zenoh client, against the robot secured with
mutual TLS and the generated access control (certificates made by `home-emergency certs`)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import zenoh

from behaviours.context import TreeContext
from interfaces.messages import Outcome
from interfaces.session import ZenohSettings, payload_bytes
from robot_app.config import load_config
from robot_app.demo import demo_episode
from robot_app.launch import (
    new_stack,
    start_backend,
    start_perception,
    start_skills,
    start_world_model,
)
from robot_app.runner import TreeRunner
from tests.conftest import free_port

ATTACKER = Path(__file__).with_name("attacker.py")
ROOT_KEY = "homeemergency/robot"


@dataclass
class Pki:
    dir: Path
    endpoint: str

    def config(self, role: str) -> Path:
        return self.dir / ("zenoh-hub.json5" if role == "robot" else f"zenoh-{role}.json5")


def make_pki(out: Path) -> Pki:
    endpoint = f"tls/127.0.0.1:{free_port()}"
    done = subprocess.run(
        [sys.executable, "-m", "robot_app.cli", "certs", "--out", str(out), "--listen", endpoint],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return Pki(out, endpoint)


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    return make_pki(tmp_path_factory.mktemp("pki"))


@dataclass
class Spy:
    """What reached the robot's own session, on the keys the attacker forges."""

    samples: dict[str, list[bytes]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def watch(self, session: zenoh.Session, key: str) -> zenoh.Subscriber[None]:
        def on(sample: zenoh.Sample) -> None:
            with self.lock:
                self.samples.setdefault(key, []).append(payload_bytes(sample))

        return session.declare_subscriber(f"{ROOT_KEY}/{key}", on)

    def forged(self, key: str, marker: bytes) -> int:
        with self.lock:
            return sum(marker in s for s in self.samples.get(key, []))


def run_attacked_episode(
    pki: Pki, role: str, tmp_path: Path
) -> tuple[dict[str, Any], Outcome | None, dict[str, Any]]:
    """One fall episode on the secured robot while the attacker runs; its report and outcome."""
    cfg = load_config()
    stack = new_stack(ZenohSettings(config_file=str(pki.config("robot"))))
    spy = Spy()
    subs = [
        spy.watch(stack.session, k)
        for k in (
            "health/microphone",
            "event/audio",
            "alert",
            "world/observation",
            "skill/navigate/cancel",
            "skill/verify/result",
        )
    ]
    stop_file = tmp_path / f"stop-{role}"
    attacker = subprocess.Popen(
        [sys.executable, str(ATTACKER), pki.endpoint, ROOT_KEY, str(pki.dir), role, str(stop_file)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        from sim_backend.scene import load_scene
        from tests.conftest import EXAMPLE_HOME

        scene = load_scene(EXAMPLE_HOME)
        world = start_backend(stack, scene, demo_episode(positive=True))
        start_skills(stack, cfg)
        start_perception(stack, cfg)
        start_world_model(stack, cfg, scene)
        assert attacker.stdout is not None
        assert attacker.stdout.readline().strip() == "ready"
        context = TreeContext(stack.session, stack.keys, cfg.tree)
        runner = TreeRunner(context)
        runner.setup()
        outcome = runner.run(until=lambda r: r.outcome is not None, max_wall_s=60)
        # Let the alert be resent and (for a monitor) acknowledged while attacks go on.
        assert stack.outbox is not None
        end = time.monotonic() + 3 * cfg.alert.resend_s + 1
        while time.monotonic() < end and stack.outbox.pending() and role == "monitor":
            time.sleep(0.05)
        runner.shutdown()
        context.close()
        stop_file.touch()
        # (read(), not communicate(): readline() above may have buffered the rest)
        out = attacker.stdout.read()
        attacker.wait(timeout=30)
        assert out.strip(), attacker.stderr.read()[-2000:] if attacker.stderr else ""
        report = json.loads(out.strip().splitlines()[-1])
        robot = {
            "forged_health": spy.forged("health/microphone", b"forged"),
            "forged_event": spy.forged("event/audio", str(2**62).encode()),
            "forged_alert": spy.forged("alert", b"forged-room"),
            "forged_observation": spy.forged("world/observation", b"room_checked"),
            "forged_cancel": spy.forged("skill/navigate/cancel", b"0" * 12),
            "forged_result": spy.forged("skill/verify/result", b"forged"),
            "outbox": stack.outbox.all(),
            "steps": world.steps,
        }
        print(
            f"[measured] attacker {role}: {json.dumps(report)}; reached the robot: "
            f"{ {k: v for k, v in robot.items() if k.startswith('forged')} }; "
            f"outcome {getattr(outcome, 'outcome', None)} {getattr(outcome, 'alert_room', '')}"
        )
        return report, outcome, robot
    finally:
        stop_file.touch()
        if attacker.poll() is None:
            attacker.kill()
        for s in subs:
            s.undeclare()  # type: ignore[no-untyped-call]
        stack.close()


NOTHING_REACHED = {
    "forged_health": 0,
    "forged_event": 0,
    "forged_alert": 0,
    "forged_observation": 0,
    "forged_cancel": 0,
    "forged_result": 0,
}


@pytest.mark.slow
def test_a_client_without_a_certificate_cannot_even_connect(pki: Pki, tmp_path: Path) -> None:
    report, outcome, robot = run_attacked_episode(pki, "none", tmp_path)
    assert report["connected"] is False
    assert outcome is not None and outcome.outcome == "alert"
    assert outcome.alert_room == "office"
    assert {k: robot[k] for k in NOTHING_REACHED} == NOTHING_REACHED
    assert robot["outbox"][0]["acked_at"] is None  # nobody could acknowledge it


@pytest.mark.slow
def test_the_monitor_certificate_may_only_read_alerts_and_acknowledge(
    pki: Pki, tmp_path: Path
) -> None:
    report, outcome, robot = run_attacked_episode(pki, "monitor", tmp_path)
    assert report["connected"] is True and report["rounds"] > 0
    # Every attack of the issue failed: the episode went as without the attacker.
    assert outcome is not None and outcome.outcome == "alert"
    assert outcome.alert_room == "office"
    assert {k: robot[k] for k in NOTHING_REACHED} == NOTHING_REACHED
    # It read no goal ids, camera JPEGs, audio or world state, and served no goal.
    assert report["feedback_seen"] == 0
    assert report["sensor_samples"] == 0
    assert report["capture_replies"] == 0
    assert report["world_query_replies"] == 0
    assert report["goal_queries_received"] == 0
    assert report["rogue_goal_replies"] == 0
    # What a monitor is for: it saw the real alert and its ack is recorded as the
    # authenticated role, whatever name it claimed.
    assert report["alerts_seen"] > 0
    (entry,) = robot["outbox"]
    assert entry["acked_at"] is not None
    assert entry["acked_role"] == "monitor" and entry["acked_by"] == "attacker"


@pytest.mark.slow
def test_monitor_command_acknowledges_the_signed_alert_over_mtls(pki: Pki) -> None:
    from interfaces.action import ActionClient
    from interfaces.messages import ALERT, AlertGoal, EmergencyClass

    cfg = load_config(overrides={"alert.resend_s": 0.5})
    stack = new_stack(ZenohSettings(config_file=str(pki.config("robot"))))
    start_skills(stack, cfg)
    monitor = subprocess.Popen(
        [sys.executable, "-m", "robot_app.cli", "monitor", "--zenoh", str(pki.config("monitor"))]
        + ["--ack", "--json", "--seconds", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    client = ActionClient(stack.session, stack.keys, ALERT)
    try:
        assert client.wait_for_server(5.0)
        goal = AlertGoal(emergency_class=EmergencyClass.FALL, room="office", position=(7.4, 2.6))
        assert client.wait(client.send(goal, 5.0)).status == "succeeded"
        assert stack.outbox is not None
        end = time.monotonic() + 30
        while stack.outbox.pending() and time.monotonic() < end:
            time.sleep(0.05)
        (entry,) = stack.outbox.all()
        assert entry["acked_role"] == "monitor" and entry["acked_by"] == "monitor"
    finally:
        monitor.terminate()
        out, err = monitor.communicate(timeout=15)
        client.close()
        stack.close()
    alerts = [json.loads(line) for line in out.splitlines() if '"kind": "alert"' in line]
    assert alerts and alerts[0]["room"] == "office", (out, err[-2000:])

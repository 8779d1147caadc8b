"""Components in their own processes over mutual TLS with the generated access control,
each with its role's certificate; and deaths (kill -9, SIGSTOP) noticed in time."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from behaviours.context import TreeContext
from interfaces.session import ZenohSettings, undeclare
from robot_app.config import load_config
from robot_app.demo import demo_episode
from robot_app.launch import (
    Stack,
    new_stack,
    start_backend,
    start_perception,
    start_skills,
    start_world_model,
)
from robot_app.runner import TreeRunner
from sim_backend.scene import Scene
from sim_backend.world import SimWorld
from tests.app.systemd_notify import NotifySocket
from tests.security.test_attacks import Pki, make_pki

CLI = [sys.executable, "-m", "robot_app.cli", "-v", "run"]
GOAL_CLIENT = Path(__file__).with_name("goal_client.py")
LEASE_S = 2.0


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    return make_pki(tmp_path_factory.mktemp("pki"))


def _spawn(
    pki: Pki, role: str, args: list[str], log: Path, env: dict[str, str] | None = None
) -> subprocess.Popen[bytes]:
    fh = log.open("wb")
    return subprocess.Popen(
        CLI + ["--only", role, "--zenoh", str(pki.config(role)), *args],
        stdout=fh,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        env={**os.environ, **(env or {})},
    )


def _end(proc: subprocess.Popen[Any]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGCONT)
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)


def _hub(pki: Pki, scene: Scene, parts: tuple[str, ...]) -> tuple[Stack, SimWorld]:
    """The listening process (CN robot): it enforces the access control on the others."""
    cfg = load_config()
    stack = new_stack(ZenohSettings(config_file=str(pki.config("robot"))))
    world = start_backend(stack, scene, demo_episode(positive=True))
    if "skills" in parts:
        start_skills(stack, cfg)
    start_perception(stack, cfg)
    start_world_model(stack, cfg, scene)
    return stack, world


@pytest.mark.slow
def test_an_episode_across_processes_with_role_certificates(
    pki: Pki, example_scene: Scene, tmp_path: Path
) -> None:
    """Skills and the tree each run with their own certificate: the role table lets
    through exactly what an episode needs."""
    stack, _ = _hub(pki, example_scene, ())
    skills = _spawn(pki, "skills", [], tmp_path / "skills.log")
    try:
        tree = subprocess.run(
            CLI
            + ["--only", "tree", "--zenoh", str(pki.config("tree")), "--json"]
            + ["--max-wall-s", "90", "--set", "tree.setup_timeout_s=60"],
            capture_output=True,
            text=True,
            timeout=150,
        )
        log = (tmp_path / "skills.log").read_text(errors="replace")[-2000:]
        assert tree.returncode == 0, (tree.stdout, tree.stderr[-2000:], log)
        outcome = json.loads(tree.stdout.strip().splitlines()[-1])
        assert (outcome["outcome"], outcome["alert_room"]) == ("alert", "office")
        assert stack.outbox is None  # the alert went through the skills process's outbox
    finally:
        _end(skills)
        stack.close()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["kill-9", "sigstop"])
def test_a_goal_stops_when_its_sender_dies(
    pki: Pki, example_scene: Scene, tmp_path: Path, sig: signal.Signals
) -> None:
    """Deadman: the skills stop a goal whose client's liveliness token went (a killed
    process: at once; a hung one: when its lease expires), instead of driving on."""
    stack, world = _hub(pki, example_scene, ("skills",))
    assert stack.navigate is not None
    # A real base takes time per step; pace the sim so one goal lasts seconds.
    backend = stack.navigate.backend
    step = backend.step

    def paced(action: str) -> Any:
        time.sleep(0.08)
        return step(action)

    backend.step = paced  # type: ignore[method-assign]
    target = (7.4, 2.6)  # the office, ~60 steps away
    client = subprocess.Popen(
        [sys.executable, str(GOAL_CLIENT), str(pki.config("tree")), *map(str, target)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        end = time.monotonic() + 60
        while world.path_length < 0.3 and time.monotonic() < end and client.poll() is None:
            time.sleep(0.01)
        assert world.path_length >= 0.3, client.stdout.read() if client.stdout else ""
        os.killpg(client.pid, sig)
        t_sig = time.monotonic()
        last_steps, last_change = world.steps, t_sig
        while time.monotonic() - last_change < 1.5 and time.monotonic() - t_sig < 15:
            if world.steps != last_steps:
                last_steps, last_change = world.steps, time.monotonic()
            time.sleep(0.005)
        stopped_after = last_change - t_sig
        left = float(np.hypot(world.x - target[0], world.y - target[1]))
        print(
            f"[measured] navigate stopped {stopped_after:.2f} s after {sig.name} of its sender, "
            f"{left:.1f} m short of the target"
        )
        assert left > 1.0  # it did not drive on to the target
        bound = 2.0 if sig == signal.SIGKILL else LEASE_S + 1.0
        assert stopped_after < bound, f"still driving {stopped_after:.2f} s after {sig.name}"
    finally:
        _end(client)
        stack.close()


@pytest.mark.slow
def test_a_stopped_skills_process_is_waited_for_and_the_incident_goes_on(
    pki: Pki, example_scene: Scene, tmp_path: Path
) -> None:
    """Hung mid-goal, the skills process is noticed when its lease expires and the
    response waits; continued, it joins again over mTLS and the incident ends as it should."""
    cfg = load_config()
    stack, world = _hub(pki, example_scene, ())
    skills = _spawn(pki, "skills", [], tmp_path / "skills.log")
    try:
        # The skills process takes its time to start on a busy machine.
        settings = cfg.tree.model_copy(update={"setup_timeout_s": 60.0})
        context = TreeContext(stack.session, stack.keys, settings)
        runner = TreeRunner(context)
        runner.setup()
        stopped_at: list[float] = []
        noticed_at: list[float] = []

        def stop_mid_goal() -> bool:
            if not stopped_at and world.path_length > 0.5:
                os.killpg(skills.pid, signal.SIGSTOP)  # hung, not dead: only the lease tells
                stopped_at.append(time.monotonic())
            elif stopped_at and not noticed_at and runner.incident.report.down is not None:
                noticed_at.append(time.monotonic())
                os.killpg(skills.pid, signal.SIGCONT)
            return False

        outcome = runner.run(
            until=lambda r: r.outcome is not None, max_wall_s=90, stop=stop_mid_goal
        )
        timeline = runner.incident.timeline
        runner.shutdown()
        context.close()
        log = (tmp_path / "skills.log").read_text(errors="replace")[-2000:]
        assert noticed_at, (outcome, log)
        noticed = noticed_at[0] - stopped_at[0]
        print(f"[measured] SIGSTOP of skills noticed in {noticed:.2f} s (mTLS)")
        assert noticed < LEASE_S + 1.0, f"took {noticed:.2f} s to notice"
        assert outcome is not None, log
        assert (outcome.outcome, outcome.alert_room) == ("alert", "office"), outcome
        waited = [e for e in timeline if e["kind"] == "waiting"]
        assert waited and waited[0]["code"] in ("SERVER_DIED", "SERVER_UNAVAILABLE")
        assert any(e["kind"] == "resumed" for e in timeline)
    finally:
        _end(skills)
        stack.close()


@pytest.mark.slow
def test_a_component_service_watchdog_hears_the_others_through_the_access_control(
    pki: Pki, example_scene: Scene, tmp_path: Path
) -> None:
    """The skills process as a service, with its role's certificate: its watchdog is fed
    only while the components in other processes are alive, as the hub lets it see."""
    stack, _ = _hub(pki, example_scene, ())
    notify = NotifySocket(tmp_path / "skills.notify")
    env = {"NOTIFY_SOCKET": str(notify.path), "WATCHDOG_USEC": "1000000"}
    skills = _spawn(pki, "skills", ["--service"], tmp_path / "skills.log", env)
    tree = stack.session.liveliness().declare_token(stack.keys.alive("tree"))  # a tree elsewhere
    try:
        log = tmp_path / "skills.log"
        fed = notify.wait_for(lambda m: m == "WATCHDOG=1", 90)
        assert fed, log.read_text(errors="replace")[-2000:]
        undeclare(tree)  # the tree's process is gone
        end = time.monotonic() + 10
        while "not feeding the systemd watchdog: tree not alive" not in log.read_text():
            assert time.monotonic() < end, log.read_text(errors="replace")[-2000:]
            time.sleep(0.05)
        count = notify.count("WATCHDOG=1")
        time.sleep(1.5)  # two watchdog periods: nothing may come
        assert notify.count("WATCHDOG=1") == count
        tree = stack.session.liveliness().declare_token(stack.keys.alive("tree"))
        end = time.monotonic() + 10
        while notify.count("WATCHDOG=1") == count:
            assert time.monotonic() < end, "the watchdog was not fed again"
            time.sleep(0.05)
    finally:
        undeclare(tree)
        _end(skills)
        notify.close()
        stack.close()

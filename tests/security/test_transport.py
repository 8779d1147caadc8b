"""Authentication and ownership without the network: the role table, configs, signatures,
goal ownership, the deadman, restart-safe sequence numbers, typed backend failures."""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, NoReturn

import pytest
import zenoh

from behaviours.actions import new_sound
from behaviours.state import event_id
from interfaces.action import ActionClient, ActionServer, GoalContext
from interfaces.backend import BackendError
from interfaces.keys import Keys
from interfaces.messages import (
    ALERT,
    NAVIGATE,
    SCAN,
    VERIFY,
    Alert,
    AlertGoal,
    AudioEvent,
    EmergencyClass,
    ErrorCode,
    Message,
    NavigateGoal,
    NavigateResult,
    ScanGoal,
    ScanResult,
    SkillCancel,
    SkillResult,
    VerifyGoal,
    VerifyResult,
    result_type,
)
from interfaces.messages import decode as decode_msg
from interfaces.security import (
    ACL_MESSAGES,
    AlertSigner,
    AlertVerifier,
    TlsFiles,
    access_control,
    roles,
)
from interfaces.session import JSON, ZenohSettings, build_config, payload_bytes, undeclare
from robot_app.certs import deploy_examples
from robot_app.cli import main as cli_main
from skills.alert import AlertSkill, Outbox

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    assert cli_main(["certs", "--out", str(out), "--listen", "tls/127.0.0.1:7448"]) == 0
    return out


def test_acl_is_default_deny_and_grants_each_role_only_its_keys() -> None:
    keys = Keys()
    acl = access_control(keys)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert {r["permission"] for r in acl["rules"]} == {"allow"}
    for rule in acl["rules"]:
        assert set(rule["messages"]) <= set(ACL_MESSAGES)
        assert all(k.startswith(keys.root + "/") for k in rule["key_exprs"])
    monitor = roles(keys)["monitor"]
    assert monitor.publish == (keys.alert_ack,)
    assert not monitor.serve and not monitor.query and not monitor.tokens
    # The flaw of the old example: a monitor could put on health/** and tree/**.
    monitor_puts = {
        k
        for r in acl["rules"]
        if r["id"].startswith("monitor-") and "put" in r["messages"] and "ingress" in r["flows"]
        for k in r["key_exprs"]
    }
    assert monitor_puts == {keys.alert_ack}
    table = roles(keys)
    # One role per job: skill goals and cancels only from the tree, audio events and
    # microphone health only from perception, world/query answered only by the world model.
    goal_queriers = {n for n, r in table.items() if keys.skill_goal("navigate") in r.query}
    cancellers = {n for n, r in table.items() if keys.skill_cancel("navigate") in r.publish}
    assert goal_queriers == cancellers == {"tree"}
    assert {n for n, r in table.items() if keys.audio_event in r.publish} == {"perception"}
    assert {n for n, r in table.items() if keys.health("microphone") in r.publish} == {"perception"}
    assert {n for n, r in table.items() if keys.world_query in r.serve} == {"world_model"}
    assert {n for n, r in table.items() if keys.skill_result("verify") in r.publish} == {"skills"}


def test_the_shipped_tls_configs_are_what_the_generator_writes() -> None:
    for name, text in deploy_examples().items():
        shipped = (ROOT / "config" / "deploy" / name).read_text(encoding="utf-8")
        assert shipped == text, f"config/deploy/{name} is stale: regenerate it (docs/security.md)"
        zenoh.Config.from_json5(text)  # Zenoh accepts it


def test_a_zenoh_file_is_honoured_and_command_line_endpoints_only_add(tmp_path: Path) -> None:
    f = tmp_path / "z.json5"
    f.write_text(
        '{mode: "client", connect: {endpoints: ["tcp/127.0.0.1:7000"]},'
        " scouting: {gossip: {enabled: true}}}"
    )
    conf = build_config(
        ZenohSettings(mode="peer", listen=("tcp/127.0.0.1:7001",), config_file=str(f))
    )

    def get(key: str) -> Any:
        return json.loads(conf.get_json(key))

    assert get("mode") == "client"  # the file's, not the command line's default
    assert get("connect/endpoints") == ["tcp/127.0.0.1:7000"]
    assert get("listen/endpoints") == ["tcp/127.0.0.1:7001"]
    assert get("scouting/gossip/enabled") is True  # the file's
    assert get("scouting/multicast/enabled") is False  # unset in the file: off, not Zenoh's on
    assert get("transport/link/tx/lease") == 2000


def test_listening_beyond_loopback_without_tls_is_warned_about(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # Configs are only built here, never opened: no socket is bound. 192.0.2.10 is a
    # documentation address (RFC 5737) standing for "a LAN interface".
    with caplog.at_level(logging.WARNING, logger="interfaces.session"):
        build_config(ZenohSettings(listen=("tcp/127.0.0.1:7447", "tls/192.0.2.10:7448")))
        assert not caplog.records
        build_config(ZenohSettings(listen=("tcp/192.0.2.10:7447",)))
    assert any("tcp/192.0.2.10:7447 without TLS" in r.getMessage() for r in caplog.records)


def test_the_systemd_unit_is_hardened_and_verifies(tmp_path: Path) -> None:
    unit = (ROOT / "config" / "systemd" / "home-emergency.service").read_text()
    for line in (
        "RestartPreventExitStatus=2",
        "StartLimitBurst=",
        "StartLimitIntervalSec=",
        "StateDirectory=home-emergency",
        "ProtectSystem=strict",
        "NoNewPrivileges=yes",
        "PrivateTmp=yes",
        "RestrictAddressFamilies=",
        "MemoryMax=",
        "WatchdogSec=",
    ):
        assert line in unit
    tool = shutil.which("systemd-analyze")
    exe = shutil.which("home-emergency") or str(Path(sys.executable).with_name("home-emergency"))
    if tool is None or not Path(exe).is_file():
        pytest.skip("systemd-analyze or the installed home-emergency script is missing")
    copy = tmp_path / "home-emergency.service"
    copy.write_text(unit.replace("/opt/home-emergency/.venv/bin/home-emergency", exe))
    done = subprocess.run([tool, "verify", str(copy)], capture_output=True, text=True)
    assert done.returncode == 0 and not done.stderr.strip(), done.stderr


def test_alert_signatures_name_a_ca_issued_alert_role(certs: Path, tmp_path: Path) -> None:
    verifier = AlertVerifier.from_file(certs / "ca.crt")
    payload = b'{"schema": "alert/1"}'
    skills = AlertSigner.from_files(TlsFiles.in_dir(certs, "skills"))
    assert verifier.check(payload, skills.attachment(payload)) is None
    assert verifier.check(payload + b" ", skills.attachment(payload)) == "bad signature"
    assert verifier.check(payload, None) == "unsigned"
    monitor = AlertSigner.from_files(TlsFiles.in_dir(certs, "monitor"))
    assert "may not raise alerts" in (verifier.check(payload, monitor.attachment(payload)) or "")
    other = tmp_path / "other"
    assert cli_main(["certs", "--out", str(other)]) == 0
    stranger = AlertSigner.from_files(TlsFiles.in_dir(other, "skills"))
    assert verifier.check(payload, stranger.attachment(payload)) == (
        "certificate not issued by the robot's CA"
    )


def _wait(cond: Any, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return bool(cond())


def test_monitor_acks_only_alerts_it_verified(
    session: zenoh.Session, certs: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from robot_app.monitor import Monitor

    keys = Keys()
    outbox = Outbox(":memory:")
    signer = AlertSigner.from_files(TlsFiles.in_dir(certs, "skills"))
    skill = AlertSkill(session, keys, outbox, resend_s=0.1, signer=signer, ack_role="monitor")
    verifier = AlertVerifier.from_file(certs / "ca.crt")
    monitor = Monitor(session, keys, ack=True, as_json=False, name="nurse", verify=verifier.check)
    forged = Alert(
        alert_id="forged",
        robot_id="robot",
        emergency_class=EmergencyClass.FIRE,
        room="kitchen",
        position=(0.0, 0.0),
        confidence=1.0,
        reasoning="forged",
        t=time.time(),
    )
    session.put(keys.alert, forged.encode(), encoding=JSON)
    assert _wait(lambda: monitor.unverified >= 1)
    server = ActionServer(session, keys, ALERT, skill.execute)
    client = ActionClient(session, keys, ALERT)
    assert client.wait_for_server(2.0)
    goal = AlertGoal(emergency_class=EmergencyClass.FALL, room="office", position=(1.0, 2.0))
    client.wait(client.send(goal, 5))
    assert _wait(lambda: not outbox.pending())
    (entry,) = outbox.all()
    assert entry["acked_role"] == "monitor" and entry["acked_by"] == "nurse"
    assert [a.alert_id for a in monitor.alerts] == [entry["alert_id"]]  # not the forged one
    assert "UNVERIFIED ALERT, not acknowledged: unsigned" in capsys.readouterr().out
    for part in (client, server, monitor, skill, outbox):
        part.close()


class _Slow:
    """A skill that runs until cancelled."""

    def __init__(self) -> None:
        self.started = threading.Event()

    def execute(self, goal: Message, ctx: GoalContext) -> NoReturn:
        self.started.set()
        while True:
            ctx.check()
            time.sleep(0.01)


def _results(
    session: zenoh.Session, keys: Keys, skill: str, result: type[Message]
) -> tuple[list[SkillResult[Any]], zenoh.Subscriber[None]]:
    got: list[SkillResult[Any]] = []
    sub = session.declare_subscriber(
        keys.skill_result(skill),
        lambda s: got.append(decode_msg(result_type(result), payload_bytes(s))),
    )
    return got, sub


def test_only_the_goals_sender_can_cancel_it(session: zenoh.Session) -> None:
    keys = Keys()
    slow = _Slow()
    server = ActionServer(session, keys, SCAN, slow.execute)
    client = ActionClient(session, keys, SCAN)
    got, sub = _results(session, keys, "scan", ScanResult)
    assert client.wait_for_server(2.0)
    handle = client.send(ScanGoal(), 30.0)
    assert slow.started.wait(2.0)
    # Someone who read the goal id off the wire cancels it: ignored.
    session.put(keys.skill_cancel("scan"), SkillCancel(goal_id=handle.goal.goal_id).encode())
    assert not _wait(lambda: bool(got), 0.3)
    client.cancel(handle)
    assert _wait(lambda: bool(got))
    assert got[0].status == "cancelled" and got[0].goal_id == handle.goal.goal_id
    assert server.dropped.dropped == 1
    client.close()
    server.close()
    sub.undeclare()  # type: ignore[no-untyped-call]


def test_a_goal_stops_when_its_client_goes(session: zenoh.Session) -> None:
    keys = Keys()
    slow = _Slow()
    server = ActionServer(session, keys, NAVIGATE, slow.execute)
    client = ActionClient(session, keys, NAVIGATE)
    got, sub = _results(session, keys, "navigate", NavigateResult)
    assert client.wait_for_server(2.0)
    client.send(NavigateGoal(target=(1.0, 1.0)), 30.0)
    assert slow.started.wait(2.0)
    t0 = time.monotonic()
    client.close()  # its liveliness token goes, as when its process is killed
    assert _wait(lambda: bool(got), 2.0)
    assert got[0].status == "cancelled" and time.monotonic() - t0 < 1.0
    server.close()
    sub.undeclare()  # type: ignore[no-untyped-call]


def test_a_dead_backend_is_one_typed_failure_not_tracebacks(
    session: zenoh.Session, caplog: pytest.LogCaptureFixture
) -> None:
    keys = Keys()

    def execute(goal: VerifyGoal, ctx: GoalContext) -> VerifyResult:
        raise BackendError("backend/step: no backend answered within 5.0 s")

    server = ActionServer(session, keys, VERIFY, execute)
    client = ActionClient(session, keys, VERIFY)
    assert client.wait_for_server(2.0)
    with caplog.at_level(logging.WARNING):
        codes = [client.wait(client.send(VerifyGoal(), 5.0)).code for _ in range(3)]
    assert codes == [ErrorCode.BACKEND_ERROR] * 3
    warnings = [r for r in caplog.records if "backend unavailable" in r.getMessage()]
    assert len(warnings) == 1 and not any(r.exc_info for r in caplog.records)
    client.close()
    server.close()


def _event(seq: int, epoch: str) -> AudioEvent:
    return AudioEvent(
        label="Thump, thud",
        score=1.0,
        emergency_class=EmergencyClass.FALL,
        t=time.time(),
        window_start=time.time() - 4,
        seq=seq,
        epoch=epoch,
    )


def test_a_restarted_or_forged_sequence_does_not_hide_later_sounds() -> None:
    heard = event_id(_event(41, "a"))
    assert not new_sound(_event(41, "a"), heard)  # the same event seen again
    # Perception (or the microphone) restarted: seq from 1 again, in a new epoch.
    assert new_sound(_event(1, "b"), heard)
    # One forged event with a huge seq (2**62 does not even decode: integers are
    # bounded by 2**53) is taken once; the next real one is still new.
    heard = event_id(_event(2**53, "a"))
    assert new_sound(_event(42, "a"), heard)


def test_the_watchdog_is_fed_only_while_every_component_is_alive() -> None:
    from robot_app.config import load_config
    from robot_app.launch import new_stack, start_skills
    from robot_app.service import AliveWatch

    stack = new_stack()
    try:
        start_skills(stack, load_config())
        watch = AliveWatch(stack, ["skills"])
        assert _wait(watch.ok)
        scan = next(p for p in stack.parts if isinstance(p, ActionServer) and p.name == "scan")
        scan.close()  # the scan skill dies: its token and its worker go
        assert _wait(lambda: not watch.ok())
        assert _wait(lambda: watch.missing() == ["scan", "scan worker"])
        watch.close()
    finally:
        stack.close()


def test_the_watchdog_waits_for_the_components_in_other_processes() -> None:
    from robot_app.config import load_config
    from robot_app.launch import COMPONENTS, new_stack, start_skills
    from robot_app.service import AliveWatch, composition

    assert composition(["skills"]) == composition(["hub"]) == list(COMPONENTS)
    assert composition(["sim_base"]) == ["sim_base"]  # a robot's base stand-in answers for itself
    stack = new_stack()
    try:
        start_skills(stack, load_config())
        watch = AliveWatch(stack, composition(["skills"]))
        others = ["backend", "listen", "tree", "world_model"]
        assert _wait(lambda: watch.missing() == others)
        # The other processes' tokens, as they reach this one over the network.
        tokens = [stack.session.liveliness().declare_token(stack.keys.alive(t)) for t in others]
        assert _wait(watch.ok)
        undeclare(tokens.pop(others.index("tree")))  # the tree's process dies
        assert _wait(lambda: watch.missing() == ["tree"])
        undeclare(*tokens)
        watch.close()
    finally:
        stack.close()

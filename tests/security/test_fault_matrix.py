"""The fault matrix: every process of the split composition killed (kill -9) or hung
(SIGSTOP), idle and mid-episode; each noticed in time, and recovered on restart.

One composition serves every case, each component in its own process as
``home-emergency run --only ...`` starts it, over loopback TCP (scouting off):

    hub          --only hub --listen EP --service   no component: the session the others join
    backend      --only backend --connect EP ...    the simulator (a seeded fall, or nothing)
    skills       --only skills --connect EP
    world_model  --only world_model --connect EP ...
    perception   --only perception --connect EP
    tree         --only tree --connect EP --service keeps the open incident in its state dir

A monitor in this process (a Zenoh client of the hub, like a caregiver's) watches
the liveliness tokens, ``health/tree`` and the outcomes; the hub runs with a notify
socket, and its watchdog must stop being fed while any other process is dead or
hung and be fed again once it is back.

Noticed: a skill, the world model, perception or the backend on ``health/tree``
(the tree names it); the tree and the hub by their tokens going (a dead tree cannot
speak; a dead hub cuts everyone off). Within 2 s of a kill -9, within the 2 s lease
(+1 s) of a SIGSTOP. Recovered: SIGCONT, or the same command started again; every
token back, the watchdog fed, and mid-episode the open incident goes on (a
restarted tree resumes it from its state dir) and ends with the alert in the office.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh

from interfaces.keys import Keys
from interfaces.messages import Health, Outcome, Pose, decode
from interfaces.security import ROBOT_SKILLS
from interfaces.session import ZenohSettings, open_session, payload_bytes, undeclare
from robot_app.demo import demo_episode
from sim_backend.episode import AudioSpec, save_episodes
from tests.app.systemd_notify import NotifySocket
from tests.conftest import EXAMPLE_HOME, free_port

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

CLI = [sys.executable, "-m", "robot_app.cli", "-v", "run", "--set", "robot.backend=sim"]
LEASE_S = 2.0
KILL_BOUND_S = 2.0
STOP_BOUND_S = LEASE_S + 1.0
WATCHDOG_USEC = 1_000_000  # fed every 0.5 s while all is well
FALL, QUIET = 0, 1  # episode indices in the file
TOKENS = ("backend", *ROBOT_SKILLS, "listen", "world_model", "tree")
# What the tree names on health/tree when the component is gone.
NAMED_AS = {
    "backend": "backend not running",
    "skills": "navigate",
    "world_model": "world_model",
    "perception": "perception not running",
}
PROCESSES = ("hub", "backend", "skills", "world_model", "perception", "tree")
SIGNALS = {"kill-9": signal.SIGKILL, "sigstop": signal.SIGSTOP}
PHASES = ("mid-episode", "idle")
TOLD = "told the world model the open incident"
# Seconds from the signal to its notice, by (process, signal): printed at the end.
MEASURED: dict[tuple[str, str], list[float]] = {}
CASES = [(p, s, ph) for p in PROCESSES for s in SIGNALS for ph in PHASES]


@dataclass
class Proc:
    """One process of the composition, started again with the same command."""

    name: str
    args: list[str]
    logs: Path
    env: dict[str, str] = field(default_factory=dict)
    popen: subprocess.Popen[bytes] | None = None
    starts: int = 0
    stopped: bool = False

    def start(self) -> None:
        self.starts += 1
        fh = self.log.open("wb")
        self.popen = subprocess.Popen(
            CLI + self.args,
            stdout=fh,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, **self.env},
        )
        fh.close()

    @property
    def log(self) -> Path:
        return self.logs / f"{self.name}.{self.starts}.log"

    def running(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def send(self, sig: signal.Signals) -> None:
        assert self.popen is not None
        os.killpg(self.popen.pid, sig)
        if sig == signal.SIGSTOP:
            self.stopped = True
        elif sig == signal.SIGCONT:
            self.stopped = False

    def end(self, sig: signal.Signals = signal.SIGTERM) -> None:
        if not self.running():
            return
        assert self.popen is not None
        self.send(signal.SIGCONT)
        self.send(sig)
        try:
            self.popen.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.send(signal.SIGKILL)
            self.popen.wait(timeout=10)

    def tail(self) -> str:
        return f"--- {self.log.name}\n" + self.log.read_text(errors="replace")[-2500:]


class Monitor:
    """A client of the hub that records tokens, health/tree, outcomes and the pose."""

    def __init__(self, endpoint: str) -> None:
        self.keys = Keys()
        self.session = open_session(ZenohSettings(mode="client", connect=(endpoint,)))
        self._lock = threading.Lock()
        self.tokens: dict[str, bool] = {}
        self.token_log: list[tuple[float, str, bool]] = []
        self.health: list[tuple[float, Health]] = []
        self.outcomes: list[tuple[float, Outcome]] = []
        self.pose: Pose | None = None
        k = self.keys
        self._subs = [
            self.session.liveliness().declare_subscriber(k.alive_all, self._on_token, history=True),
            self.session.declare_subscriber(k.health("tree"), self._on_health),
            self.session.declare_subscriber(k.outcome, self._on_outcome),
            self.session.declare_subscriber(k.pose, self._on_pose),
        ]

    def _on_token(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        up = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            self.tokens[name] = up
            self.token_log.append((time.monotonic(), name, up))

    def _on_health(self, sample: zenoh.Sample) -> None:
        h = decode(Health, payload_bytes(sample))
        with self._lock:
            self.health.append((time.monotonic(), h))

    def _on_outcome(self, sample: zenoh.Sample) -> None:
        o = decode(Outcome, payload_bytes(sample))
        with self._lock:
            self.outcomes.append((time.monotonic(), o))

    def _on_pose(self, sample: zenoh.Sample) -> None:
        p = decode(Pose, payload_bytes(sample))
        with self._lock:
            self.pose = p

    def all_alive(self) -> bool:
        with self._lock:
            return all(self.tokens.get(t) for t in TOKENS)

    def token_gone_at(self, name: str, after: float) -> float | None:
        with self._lock:
            gone = (t for t, n, up in self.token_log if n == name and not up and t > after)
            return next(gone, None)

    def degraded_at(self, words: str, after: float) -> float | None:
        with self._lock:
            said = (
                t
                for t, h in self.health
                if t > after and h.state == "degraded" and words in h.message
            )
            return next(said, None)

    def tree_ok(self, quiet_s: float = 2.5) -> bool:
        """health/tree says ok, or has not repeated a degraded state lately (it does every 2 s)."""
        with self._lock:
            if not self.health:
                return True
            t, h = self.health[-1]
        return h.state == "ok" or time.monotonic() - t > quiet_s

    def outcomes_after(self, after: float) -> list[Outcome]:
        with self._lock:
            return [o for t, o in self.outcomes if t > after]

    def moved(self, start: tuple[float, float], metres: float) -> bool:
        with self._lock:
            p = self.pose
        return p is not None and math.dist((p.x, p.y), start) > metres

    def close(self) -> None:
        undeclare(*self._subs)
        self.session.close()  # type: ignore[no-untyped-call]


def wait(what: str, cond: Callable[[], bool], timeout_s: float, comp: Composition) -> float:
    """Poll ``cond`` until it holds; the seconds it took."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"{what}: not within {timeout_s} s\n{comp.tails()}")
        time.sleep(0.01)
    return time.monotonic() - t0


class Composition:
    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.state = tmp / "state"
        episodes = tmp / "episodes.jsonl"
        fall = demo_episode(positive=True)
        # Idle listening steps the simulator: a budget no case can use up.
        fall = dataclasses.replace(fall, step_budget=1_000_000)
        quiet = dataclasses.replace(
            fall, id="demo-quiet", audio=AudioSpec(sound="silence"), step_budget=1_000_000
        )
        self.start_xy = (fall.start[0], fall.start[1])
        save_episodes([fall, quiet], episodes)
        self.notify = NotifySocket(tmp / "hub.notify")
        ep, scene = self.endpoint, str(EXAMPLE_HOME)
        logs = tmp / "logs"
        logs.mkdir()
        hub_env = {"NOTIFY_SOCKET": str(self.notify.path), "WATCHDOG_USEC": str(WATCHDOG_USEC)}
        tree = ["--only", "tree", "--service", "--connect", ep]
        tree += ["--set", f"robot.state_dir={self.state}", "--set", "tree.setup_timeout_s=30"]
        self.procs = {
            "hub": Proc("hub", ["--only", "hub", "--listen", ep, "--service"], logs, hub_env),
            "backend": Proc("backend", self.backend_args(QUIET), logs),
            "skills": Proc("skills", ["--only", "skills", "--connect", ep], logs),
            "world_model": Proc(
                "world_model", ["--only", "world_model", "--connect", ep, "--scene", scene], logs
            ),
            "perception": Proc("perception", ["--only", "perception", "--connect", ep], logs),
            "tree": Proc("tree", tree, logs),
        }
        self.episodes = episodes
        self.monitor: Monitor | None = None

    def backend_args(self, index: int) -> list[str]:
        return [
            "--only",
            "backend",
            "--connect",
            self.endpoint,
            "--scene",
            str(EXAMPLE_HOME),
            "--episode",
            str(self.tmp / "episodes.jsonl"),
            "--index",
            str(index),
        ]

    @property
    def mon(self) -> Monitor:
        assert self.monitor is not None
        return self.monitor

    def start(self) -> None:
        self.procs["hub"].start()
        self.monitor = Monitor(self.endpoint)  # retries until the hub listens
        self.procs["backend"].start()
        wait("the backend", lambda: bool(self.mon.tokens.get("backend")), 90, self)
        for name in ("skills", "world_model", "perception", "tree"):
            self.procs[name].start()
        self.wait_healthy(180)

    def wait_healthy(self, timeout_s: float) -> None:
        wait("every token", self.mon.all_alive, timeout_s, self)

    def prepare(self) -> None:
        """Every process running and alive, no incident open (whatever a failed case left)."""
        for p in self.procs.values():
            if p.stopped:
                p.send(signal.SIGCONT)
            if not p.running():
                p.start()
        self.wait_healthy(90)
        if (self.state / "incident.json").exists():
            tree = self.procs["tree"]
            tree.end()
            (self.state / "incident.json").unlink()
            tree.start()
            self.wait_healthy(90)

    def fresh_episode(self) -> None:
        """The fall, from its start: a new backend process; wait until the robot drives."""
        backend = self.procs["backend"]
        backend.end()
        backend.args = self.backend_args(FALL)
        backend.start()
        wait("the incident", (self.state / "incident.json").exists, 90, self)
        wait("the robot driving", lambda: self.mon.moved(self.start_xy, 0.5), 60, self)

    def watchdog_fed(self) -> int:
        return self.notify.count("WATCHDOG=1")

    def tails(self) -> str:
        return "\n".join(p.tail() for p in self.procs.values() if p.starts)

    def close(self) -> None:
        for p in reversed(list(self.procs.values())):
            p.end()
        if self.monitor is not None:
            self.monitor.close()
        self.notify.close()


@pytest.fixture(scope="module")
def composition(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Composition]:
    comp = Composition(tmp_path_factory.mktemp("faults"))
    try:
        comp.start()
        yield comp
    finally:
        comp.close()
    if MEASURED:
        for (proc, sig), times in sorted(MEASURED.items()):
            print(
                f"[measured] {proc} {sig}: noticed in median {statistics.median(times):.2f} s "
                f"(max {max(times):.2f} s, {len(times)} cases)"
            )


def _noticed_at(comp: Composition, proc: str, t_sig: float) -> float | None:
    if proc in NAMED_AS:
        return comp.mon.degraded_at(NAMED_AS[proc], t_sig)
    # A dead tree cannot say so, and a dead hub cuts the monitor off: their tokens go.
    return comp.mon.token_gone_at("tree", t_sig)


@pytest.mark.parametrize(("proc", "sig_name", "phase"), CASES, ids=["-".join(c) for c in CASES])
def test_a_fault_is_noticed_and_recovered(
    composition: Composition, proc: str, sig_name: str, phase: str
) -> None:
    comp, sig = composition, SIGNALS[sig_name]
    comp.prepare()
    if phase == "mid-episode":
        comp.fresh_episode()
    target = comp.procs[proc]
    told = comp.procs["tree"].log.read_text().count(TOLD)
    t_sig = time.monotonic()
    target.send(sig)
    bound = KILL_BOUND_S if sig == signal.SIGKILL else STOP_BOUND_S
    wait(f"{proc} {sig_name} noticed", lambda: _noticed_at(comp, proc, t_sig) is not None, 10, comp)
    noticed = (_noticed_at(comp, proc, t_sig) or 0.0) - t_sig
    MEASURED.setdefault((proc, sig_name), []).append(noticed)
    print(f"[measured] {proc} {sig_name} {phase}: noticed in {noticed:.2f} s")
    assert noticed < bound, f"{proc} {sig_name}: noticed after {noticed:.2f} s"

    if proc != "hub":  # the hub feeds it: while a component is gone it must not
        t_gone = time.monotonic()
        while time.monotonic() - t_gone < 0.6:  # one pass of its loop may have been under way
            time.sleep(0.05)
        fed = comp.watchdog_fed()
        while time.monotonic() - t_gone < 2.1:
            time.sleep(0.05)
        assert comp.watchdog_fed() == fed, f"watchdog fed while {proc} was gone"

    if sig == signal.SIGSTOP:
        target.send(signal.SIGCONT)
    else:
        if proc == "backend" and phase == "idle":
            # The same backend, in a world where nothing happens (the fall would start again).
            target.args = comp.backend_args(QUIET)
        target.start()
    fed = comp.watchdog_fed()
    wait(f"every token back after {proc} {sig_name}", comp.mon.all_alive, 90, comp)
    wait("the watchdog fed again", lambda: comp.watchdog_fed() > fed, 15, comp)
    if phase == "mid-episode":
        wait("the outcome", lambda: bool(comp.mon.outcomes_after(t_sig)), 120, comp)
        outcomes = comp.mon.outcomes_after(t_sig)
        # The incident went on: one outcome, the right one, not a "failed" and a new incident.
        assert [(o.outcome, o.alert_room) for o in outcomes] == [("alert", "office")], (
            outcomes,
            comp.tails(),
        )
        wait("the incident closed", lambda: not (comp.state / "incident.json").exists(), 10, comp)
        tree_log = comp.procs["tree"].log.read_text()
        if proc == "tree" and sig == signal.SIGKILL:
            assert "resuming the incident" in tree_log
        if proc == "world_model" and sig == signal.SIGKILL:
            # It forgot the sound and the rooms done: the tree told it again.
            assert tree_log.count(TOLD) > told
    wait("health/tree ok", comp.mon.tree_ok, 30, comp)

"""``home-emergency run``: components in this process, the rest elsewhere on the network.

Run everything in one process (``--only`` all, the default), or one component
per process on loopback TCP, e.g.::

    home-emergency run --only backend    --listen tcp/127.0.0.1:7447 --scene S --episode E
    home-emergency run --only skills     --connect tcp/127.0.0.1:7447
    home-emergency run --only world_model --connect tcp/127.0.0.1:7447 --scene S
    home-emergency run --only perception --connect tcp/127.0.0.1:7447
    home-emergency run --only tree       --connect tcp/127.0.0.1:7447 --json

``--only hub --listen EP`` runs no component, only the session the others connect
to: the components can then die and restart without taking the network down.

With ``--service`` it runs until SIGTERM, tells systemd when it is ready
(``READY=1``) and alive (``WATCHDOG=1``: only while every component of the
composition is alive, wherever it runs), and shuts down cleanly.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from behaviours.context import TreeContext
from interfaces.action import ActionServer
from interfaces.security import ROBOT_SKILLS
from interfaces.session import ZenohSettings, undeclare
from interfaces.validation import validate
from robot_app.config import AppConfig, ConfigError, RobotSettings, state_dir
from robot_app.launch import (
    COMPONENTS,
    Stack,
    new_stack,
    start_backend,
    start_perception,
    start_skills,
    start_world_model,
)
from robot_app.runner import TreeRunner
from sim_backend.episode import check_in_scene, load_episodes
from sim_backend.scene import load_scene

log = logging.getLogger(__name__)


class SystemdNotifier:
    """sd_notify(3) over the socket systemd passes in ``NOTIFY_SOCKET`` (no-op without it)."""

    def __init__(self) -> None:
        addr = os.environ.get("NOTIFY_SOCKET", "")
        self._addr = "\0" + addr[1:] if addr.startswith("@") else addr
        usec = os.environ.get("WATCHDOG_USEC", "")
        self.watchdog_s = int(usec) / 1e6 if usec.isdigit() else 0.0

    @property
    def enabled(self) -> bool:
        return bool(self._addr)

    def status(self, text: str, level: int = logging.INFO) -> None:
        """``STATUS=``: the line ``systemctl status`` shows; also logged when it changes."""
        if text != getattr(self, "_status", None):
            self._status = text
            log.log(level, "status: %s", text)
            self.notify(f"STATUS={text}")

    def notify(self, state: str) -> None:
        if not self._addr:
            return
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            try:
                sock.sendto(state.encode(), self._addr)
            except OSError as exc:
                log.warning("systemd notify failed: %s", exc)


def service_state_dir(cfg: AppConfig) -> str:
    """``$STATE_DIRECTORY`` when systemd gives one (``StateDirectory=``), else the config's."""
    return str(state_dir(cfg))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--only",
        default=None,
        help=f"components to run here, comma-separated from {', '.join(COMPONENTS)} "
        "(or sim_base: the simulator serving only the base driver contract; "
        "or hub: no component, only the session the others connect to, with --listen) "
        "(the simulator composition; with robot.backend: robot and no --scene, "
        "the robot composition runs: skills, world model, perception and tree, no simulator)",
    )
    p.add_argument(
        "--scene", type=Path, help="scene file (the sim backend and the world model need it)"
    )
    p.add_argument("--episode", type=Path, help="episode file (JSON Lines) for the sim backend")
    p.add_argument("--index", type=int, default=0, help="which episode of the file (default 0)")
    p.add_argument(
        "--zenoh",
        type=Path,
        help="a Zenoh JSON5 config file, honoured as given: --listen/--connect add endpoints "
        "to it; what it leaves unset stays safe (scouting off, no listening)",
    )
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="listen on this Zenoh endpoint, e.g. tcp/127.0.0.1:7447",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="connect to this Zenoh endpoint",
    )
    p.add_argument(
        "--robot-id",
        default=None,
        help="robot id in the key expressions (default: config robot.robot_id)",
    )
    p.add_argument(
        "--service",
        action="store_true",
        help="run until SIGTERM with systemd readiness and watchdog",
    )
    p.add_argument("--json", action="store_true", help="print the outcome as JSON (tree component)")
    p.add_argument(
        "--max-wall-s",
        type=float,
        default=300.0,
        help="give up on an episode after this long (not with --service)",
    )


def run_command(args: argparse.Namespace, cfg: AppConfig) -> int:
    sim_inputs = args.scene is not None or args.episode is not None or args.only is not None
    if cfg.robot.backend == "robot" and not sim_inputs:
        return run_robot(args, cfg)
    parts = [c.strip() for c in (args.only or ",".join(COMPONENTS)).split(",") if c.strip()]
    unknown = [c for c in parts if c not in (*COMPONENTS, "sim_base", "hub")]
    if unknown:
        raise ConfigError(
            f"--only: unknown component(s) {', '.join(unknown)}; "
            f"expected {', '.join(COMPONENTS)} (or sim_base, hub)"
        )
    if "hub" in parts and not (args.listen or args.zenoh):
        raise ConfigError(
            "--only hub: a hub is what the others connect to: give --listen (or a --zenoh file)"
        )
    if args.robot_id:  # the same rule as the config's robot.robot_id: one key chunk
        validate(RobotSettings, {"robot_id": args.robot_id}, "--robot-id")
    robot_id = args.robot_id or cfg.robot.robot_id
    # A process that only connects is a client of the peer it connects to: Zenoh
    # peers do not forward between other peers without gossip, clients route via their peer.
    mode = "client" if args.connect and not args.listen else "peer"
    settings = ZenohSettings(
        mode=mode,
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        robot_id=robot_id,
        config_file=str(args.zenoh) if args.zenoh else "",
    )
    needs_scene = "backend" in parts or "world_model" in parts or "sim_base" in parts
    if needs_scene and args.scene is None:
        raise ConfigError("--scene: the backend and the world model need the scene file")
    scene = load_scene(args.scene) if args.scene else None
    episode = None
    if "backend" in parts:
        if args.episode is None:
            raise ConfigError("--episode: the sim backend needs an episode file")
        episodes = load_episodes(args.episode)
        if not 0 <= args.index < len(episodes):
            raise ConfigError(
                f"--index: {args.episode} has {len(episodes)} episodes, got index {args.index}"
            )
        episode = episodes[args.index]
        if scene is not None:
            check_in_scene(episode, scene, f"{args.episode}: {episode.id}")

    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        log.info("signal %d: shutting down", signum)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    notifier = SystemdNotifier()
    stack: Stack = new_stack(settings)
    runner: TreeRunner | None = None
    context: TreeContext | None = None
    try:
        if "backend" in parts:
            assert scene is not None and episode is not None
            start_backend(stack, scene, episode)
        if "sim_base" in parts:
            assert scene is not None
            _start_sim_base(stack, cfg, scene)
        if "skills" in parts:
            start_skills(stack, cfg, state_dir=service_state_dir(cfg) if args.service else None)
        if "perception" in parts:
            start_perception(stack, cfg)
        if "world_model" in parts:
            assert scene is not None
            _wait_for_backend(stack, cfg)
            start_world_model(stack, cfg, scene)
        if "tree" in parts:
            context = TreeContext(stack.session, stack.keys, cfg.tree)
            # As a service the open incident is kept, so a restarted tree resumes it.
            runner = TreeRunner(context, state_dir=service_state_dir(cfg) if args.service else None)
            runner.setup()
        notifier.notify("READY=1")
        # One line per process, whatever it runs, for people and scripts to wait on.
        where = ", ".join(args.listen or args.connect) or "an embedded session"
        print(
            f"home-emergency: ready: {', '.join(parts)} for robot {robot_id!r} on {where}",
            file=sys.stderr,
            flush=True,
        )
        if runner is not None and not args.service:
            outcome = runner.run(
                until=lambda r: r.outcome is not None, max_wall_s=args.max_wall_s, stop=stop.is_set
            )
            doc = (
                outcome.to_dict()
                if outcome is not None
                else {"outcome": "failed", "message": "no outcome in time"}
            )
            print(
                json.dumps(doc)
                if args.json
                else f"outcome: {doc['outcome']} {doc.get('alert_room') or ''}".rstrip()
            )
            return 0 if outcome is not None else 1
        last_dog = 0.0
        watch = AliveWatch(stack, composition(parts)) if notifier.watchdog_s else None
        while not stop.is_set():
            if runner is not None:
                runner.tick()
                stop.wait(1.0 / cfg.tree.tick_hz)
            else:
                stop.wait(0.5)
            # Fed only while every component of the composition is alive, here or in
            # another process: systemd restarts the service when one died or hung and
            # did not come back within WatchdogSec, even if this loop goes on.
            due = time.monotonic() - last_dog > notifier.watchdog_s / 2
            if watch is not None and due and watch.ok():
                notifier.notify("WATCHDOG=1")
                last_dog = time.monotonic()
        if watch is not None:
            watch.close()
        return 0
    finally:
        notifier.notify("STOPPING=1")
        if runner is not None:
            runner.shutdown()
        if context is not None:
            context.close()
        stack.close()


def _start_sim_base(stack: Stack, cfg: AppConfig, scene: Any) -> None:
    """The simulator as a base driver only: the contract a real base serves, no discrete
    steps, no sensors (the robot composition under test brings its own)."""
    from robot_app.explore import exploration_episode, sim_settings
    from sim_backend.kinematic_base import KinematicBase
    from sim_backend.world import SimWorld

    sim = sim_settings(cfg)
    world = SimWorld(scene, exploration_episode(scene, sim), sim)
    stack.parts.append(KinematicBase(stack.session, stack.keys, world))


# Liveliness tokens each component declares.
COMPONENT_TOKENS = {
    "backend": ("backend",),
    "skills": ROBOT_SKILLS,
    "perception": ("listen",),
    "world_model": ("world_model",),
    "tree": ("tree",),
    "sim_base": ("base",),
}


def composition(parts: list[str]) -> list[str]:
    """The components of the composition a process with ``parts`` belongs to: the
    simulator composition's five, wherever each runs (a hub serves them all); a
    ``sim_base`` process stands in for a robot's base and answers for itself."""
    if any(p in COMPONENTS or p == "hub" for p in parts):
        return [*COMPONENTS, *(p for p in parts if p not in COMPONENTS and p != "hub")]
    return list(parts)


class AliveWatch:
    """Whether every component of the composition is alive: its liveliness token is
    up (heard over the network for those in other processes: a killed one's token
    goes at once, a hung one's when its lease expires) and, for those in this
    process, its worker threads run."""

    def __init__(self, stack: Stack, parts: list[str]) -> None:
        self.stack = stack
        self.expected = {t for p in parts for t in COMPONENT_TOKENS.get(p, ())}
        self._alive: set[str] = set()
        self._lock = threading.Lock()
        self._reported = ""
        self._sub = stack.session.liveliness().declare_subscriber(
            stack.keys.alive_all, self._on_token, history=True
        )

    def _on_token(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(name)
            else:
                self._alive.discard(name)

    def missing(self) -> list[str]:
        with self._lock:
            gone = sorted(self.expected - self._alive)
        gone += [
            f"{part.name} worker"
            for part in self.stack.parts
            if isinstance(part, ActionServer) and not part.alive
        ]
        return gone

    def ok(self) -> bool:
        missing = self.missing()
        report = ", ".join(missing)
        if report != self._reported:
            if missing:
                log.error("not feeding the systemd watchdog: %s not alive", report)
            else:
                log.info("every component alive again; feeding the watchdog")
            self._reported = report
        return not missing

    def close(self) -> None:
        undeclare(self._sub)


def _wait_for_backend(stack: Stack, cfg: AppConfig, timeout_s: float = 10.0) -> None:
    """The world model is built from the backend's maps: wait until a backend answers."""
    from interfaces.backend import BackendError, ZenohBackend

    backend = ZenohBackend(stack.session, stack.keys, timeout_s=1.0)
    end = time.monotonic() + timeout_s
    while True:
        try:
            backend.info()
            return
        except BackendError:
            if time.monotonic() > end:
                raise ConfigError(
                    f"no backend answered on {stack.keys.backend_info} within {timeout_s} s"
                ) from None
            time.sleep(0.2)


def _settings(args: argparse.Namespace, cfg: AppConfig) -> ZenohSettings:
    mode = "client" if args.connect and not args.listen else "peer"
    return ZenohSettings(
        mode=mode,
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        robot_id=args.robot_id or cfg.robot.robot_id,
        config_file=str(args.zenoh) if args.zenoh else "",
    )


def _describe(runner: TreeRunner | None, waiting: str) -> str:
    """What the robot is doing, for ``STATUS=``."""
    if runner is None:
        return waiting
    inc = runner.incident
    if inc.trigger is not None:
        heard = inc.trigger.event.label or "a sound"
        room = inc.search.target_room or "?"
        return f"responding: heard {heard}; searching {room}"
    return "listening"


def run_robot(args: argparse.Namespace, cfg: AppConfig) -> int:
    """The robot composition: skills, world model, perception (live microphone and
    camera) and the tree against the base driver contract; no simulator.

    A missing piece is one log line and a health state, never a stop: no microphone
    (``health/microphone`` deaf), no camera, no VLM (``degraded``, views reported
    unverified), no base driver (``health/base`` dead), no explored home yet (the
    service waits for ``map.json`` in the state directory, saying so in ``STATUS=``).
    """
    from robot_app.launch import (
        CameraStarter,
        Problem,
        load_home,
        publish_problems,
        start_microphone,
        start_robot_backend,
        start_robot_world_model,
    )
    from world_model.home_map import HomeMapError

    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        log.info("signal %d: shutting down", signum)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    notifier = SystemdNotifier()
    state = state_dir(cfg)
    state.mkdir(parents=True, exist_ok=True)
    notifier.status(f"starting: state in {state}")
    _apply_retention(state, cfg)
    stack: Stack = new_stack(_settings(args, cfg))
    runner: TreeRunner | None = None
    context: TreeContext | None = None
    camera: CameraStarter | None = None
    last_dog = 0.0
    last_health = 0.0
    ready = False
    reported: list[Problem] = []
    watch: AliveWatch | None = None

    def problems() -> list[Problem]:
        found = [p for p in (mic_problem, vlm) if p is not None]
        if camera is not None and camera.problem is not None:
            found.append(camera.problem)
        if base_problem is not None:
            found.append(base_problem)
        return found

    def keep_alive() -> None:
        nonlocal last_dog, last_health
        now = time.monotonic()
        # Fed only while every component is alive (once they run): a dead one gets a restart.
        due = notifier.watchdog_s and now - last_dog > notifier.watchdog_s / 2
        if due and (watch is None or watch.ok()):
            notifier.notify("WATCHDOG=1")
            last_dog = now
        if now - last_health > 2.0:
            current = problems()
            # A piece that came back says so once: health states are the last word heard.
            gone = {p.component for p in reported} - {p.component for p in current}
            publish_problems(stack, current + [Problem(c, "ok", "back") for c in gone])
            reported[:] = [p for p in current if p.publish]
            last_health = now

    mic_problem: Problem | None = None
    vlm: Problem | None = None
    base_problem: Problem | None = None
    try:
        mic_problem = start_microphone(stack, cfg)
        vlm = launch_vlm_problem(cfg)
        said: set[str] = set()
        for p in problems():
            log.warning("%s: %s", p.component, p.message)
            said.add(p.message)
        robot_ref: list[Any] = []
        camera = CameraStarter(
            stack, cfg, lambda: _pose_or_none(robot_ref[0]) if robot_ref else None
        )
        stack.parts.append(camera)
        if camera.problem is not None:
            log.warning("%s: %s", camera.problem.component, camera.problem.message)
        home = None
        while home is None and not stop.is_set():
            try:
                home, graph = load_home(state)
            except HomeMapError as exc:
                msg = f"waiting for an explored home: {exc} (run `home-emergency explore`)"
                notifier.status(msg, logging.WARNING)
                if not ready:
                    notifier.notify("READY=1")  # up and saying why it waits
                    ready = True
                publish_problems(stack, [Problem("world_model", "dead", msg)])
                keep_alive()
                stop.wait(2.0)
        if home is None:
            return 0
        robot = start_robot_backend(stack, cfg, home)
        robot_ref.append(robot)
        try:
            robot.info()
        except Exception as exc:
            base_problem = Problem("base", "dead", f"no base driver: {exc}")
            log.warning("base: %s", base_problem.message)
        start_skills(stack, cfg, state_dir=state, backend=robot)
        start_perception(stack, cfg, mode="stream")
        start_robot_world_model(stack, cfg, home, graph, state, robot)
        context = TreeContext(stack.session, stack.keys, cfg.tree)
        runner = TreeRunner(context)
        runner.setup()
        if notifier.watchdog_s:
            # The whole composition runs here; the base driver is another program, whose
            # absence is reported on health/base: restarting this one cannot bring it back.
            watch = AliveWatch(stack, ["skills", "perception", "world_model", "tree"])
        if not ready:
            notifier.notify("READY=1")
        notifier.status("listening")
        log.info("running: the robot composition (skills, world model, perception, tree)")
        while not stop.is_set():
            runner.tick()
            if base_problem is not None and robot.base.fresh(1.0):
                base_problem = None
                log.info("base: odometry arriving; driver up")
            notifier.status(_describe(runner, ""))
            keep_alive()
            stop.wait(1.0 / cfg.tree.tick_hz)
        return 0
    finally:
        notifier.notify("STOPPING=1")
        if watch is not None:
            watch.close()
        if runner is not None:
            runner.shutdown()
        if context is not None:
            context.close()
        stack.close()


def _apply_retention(state: Path, cfg: AppConfig) -> None:
    """Forget what is older than ``routine.retention_days`` (the routine keeps doing so hourly)."""
    from robot_app.forget_cli import forget

    days = cfg.routine.retention_days
    if days > 0:
        observations, alerts = forget(state, time.time() - days * 86400.0)
        if observations or alerts:
            log.info(
                "retention: forgot %d routine observations and %d acknowledged alerts "
                "older than %g days",
                observations,
                alerts,
                days,
            )


def launch_vlm_problem(cfg: AppConfig) -> Any:
    from robot_app.launch import vlm_problem

    return vlm_problem(cfg)


def _pose_or_none(robot: Any) -> Any:
    try:
        return robot.pose()
    except Exception:  # no odometry yet: the frame goes out without a pose
        return None

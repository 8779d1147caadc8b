"""``home-emergency run``: components in this process, the rest elsewhere on the network.

Run everything in one process (``--only`` all, the default), or one component
per process on loopback TCP, e.g.::

    home-emergency run --only backend    --listen tcp/127.0.0.1:7447 --scene S --episode E
    home-emergency run --only skills     --connect tcp/127.0.0.1:7447
    home-emergency run --only world_model --connect tcp/127.0.0.1:7447 --scene S
    home-emergency run --only perception --connect tcp/127.0.0.1:7447
    home-emergency run --only tree       --connect tcp/127.0.0.1:7447 --json

With ``--service`` it runs until SIGTERM, tells systemd when it is ready
(``READY=1``) and alive (``WATCHDOG=1``), and shuts down cleanly.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import socket
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from behaviours.context import TreeContext
from interfaces.action import ActionServer
from interfaces.security import ROBOT_SKILLS
from interfaces.session import ZenohSettings, undeclare
from robot_app.config import AppConfig, ConfigError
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
from sim_backend.episode import load_episodes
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
    given = os.environ.get("STATE_DIRECTORY", "")
    return given.split(":", 1)[0] if given else cfg.robot.state_dir


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--only",
        default=",".join(COMPONENTS),
        help=f"components to run here, comma-separated from {', '.join(COMPONENTS)}",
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
    parts = [c.strip() for c in args.only.split(",") if c.strip()]
    unknown = [c for c in parts if c not in COMPONENTS]
    if unknown:
        raise ConfigError(
            f"--only: unknown component(s) {', '.join(unknown)}; expected {', '.join(COMPONENTS)}"
        )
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
    needs_scene = "backend" in parts or "world_model" in parts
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
            runner = TreeRunner(context)
            runner.setup()
        notifier.notify("READY=1")
        log.info("running: %s", ", ".join(parts))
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
        watch = AliveWatch(stack, parts) if notifier.watchdog_s else None
        while not stop.is_set():
            if runner is not None:
                runner.tick()
                stop.wait(1.0 / cfg.tree.tick_hz)
            else:
                stop.wait(0.5)
            # Fed only while every component here is alive: systemd restarts the
            # service when one died or hung, even if the tick loop goes on.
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


# Liveliness tokens each component declares.
COMPONENT_TOKENS = {
    "backend": ("backend",),
    "skills": ROBOT_SKILLS,
    "perception": ("listen",),
    "world_model": ("world_model",),
}


class AliveWatch:
    """Whether every component this process runs is alive: its liveliness token is
    declared and its worker threads run."""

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

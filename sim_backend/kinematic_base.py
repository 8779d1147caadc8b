"""The simulator's base driver: a kinematic unicycle serving the base driver contract.

It is what a real robot's driver is to the robot composition
(``interfaces/base_driver.py``): it takes ``base/cmd_vel``, integrates it at
``rate_hz`` in real time, publishes ``base/odom`` and ``base/safety``, and
answers ``base/info``. Speeds are clipped to the limits and accelerations to
``max_accel``; the wheels stop when no command came for ``deadman_s``; a move
that would overlap an obstacle is not made and presses the bumper, which stays
pressed (forward motion refused) until the robot backs or turns away. The pose
is the :class:`~sim_backend.world.SimWorld`'s, so the simulator's camera and
verifier see what the base did.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from dataclasses import dataclass

import zenoh

from interfaces.angles import wrap
from interfaces.base_driver import BaseInfo, BaseSafety, Odometry, VelocityCommand, check_command
from interfaces.keys import Keys
from interfaces.messages import SchemaError, decode
from interfaces.session import (
    JSON,
    DropCounter,
    declare_queryable,
    payload_bytes,
    safe_handler,
    undeclare,
)
from sim_backend.world import SimWorld

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class KinematicSettings:
    max_linear: float = 0.5  # m/s
    max_angular: float = 1.5  # rad/s
    max_accel: float = 1.0  # m/s², and rad/s² for turning (×3)
    deadman_s: float = 0.5
    rate_hz: float = 50.0
    odom_hz: float = 20.0


class KinematicBase:
    """Integrates velocity commands for a :class:`SimWorld`'s robot and serves the contract."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        world: SimWorld,
        settings: KinematicSettings | None = None,
    ) -> None:
        self.world = world
        self.settings = s = settings or KinematicSettings()
        self.info = BaseInfo(
            kind="sim",
            robot_radius=world.settings.robot_radius,
            max_linear=s.max_linear,
            max_angular=s.max_angular,
            deadman_s=s.deadman_s,
            odom_hz=s.odom_hz,
        )
        self.dropped = DropCounter()
        self._lock = threading.Lock()
        self._cmd = VelocityCommand(linear=0.0, angular=0.0)
        self._cmd_at = -math.inf
        self._v = 0.0
        self._w = 0.0
        self.bumper = False
        self.bumps = 0
        self.distance = 0.0
        self._seq = 0
        self._stop = threading.Event()
        self._odom_pub = session.declare_publisher(keys.base_odom, encoding=JSON)
        self._safety_pub = session.declare_publisher(keys.base_safety, encoding=JSON)
        self._entities: list[object] = [
            session.declare_subscriber(
                keys.base_cmd_vel,
                zenoh.handlers.Callback(
                    safe_handler(
                        lambda smp: decode(VelocityCommand, payload_bytes(smp)),
                        self._on_cmd,
                        "sim base",
                        self.dropped,
                    ),
                    indirect=False,
                ),
            ),
            declare_queryable(session, keys.base_info, self._on_info, direct=True),
            session.liveliness().declare_token(keys.alive("base")),
            self._odom_pub,
            self._safety_pub,
        ]
        self._thread = threading.Thread(target=self._run, name="sim-base", daemon=True)
        self._thread.start()

    def _on_cmd(self, cmd: VelocityCommand) -> None:
        try:
            cmd = check_command(cmd, self.info)
        except SchemaError as exc:
            self.dropped.add(str(exc))
            return
        with self._lock:
            self._cmd, self._cmd_at = cmd, time.monotonic()

    def _on_info(self, query: zenoh.Query) -> None:
        query.reply(query.key_expr, self.info.encode(), encoding=JSON)

    def _run(self) -> None:
        s = self.settings
        dt = 1.0 / s.rate_hz
        odom_every = max(1, round(s.rate_hz / s.odom_hz))
        tick = 0
        next_t = time.monotonic()
        last_safety = 0.0
        while not self._stop.is_set():
            changed = self._integrate(dt)
            tick += 1
            now = time.monotonic()
            if tick % odom_every == 0:
                self._publish_odom()
            if changed or now - last_safety >= 1.0:
                self._safety_pub.put(
                    BaseSafety(
                        bumper=self.bumper,
                        cliff=False,
                        t=time.time(),
                        message="contact" if self.bumper else "",
                    ).encode()
                )
                last_safety = now
            next_t += dt
            self._stop.wait(max(0.0, next_t - time.monotonic()))
            next_t = max(next_t, time.monotonic() - dt)

    def _integrate(self, dt: float) -> bool:
        """One step of the unicycle; True when the bumper changed."""
        s = self.settings
        with self._lock:
            cmd = self._cmd if time.monotonic() - self._cmd_at <= s.deadman_s else None
        want_v, want_w = (cmd.linear, cmd.angular) if cmd is not None else (0.0, 0.0)
        if self.bumper and want_v > 0:
            want_v = 0.0  # a pressed bumper refuses forward motion, as consumer bases do
        dv, dw = s.max_accel * dt, 3.0 * s.max_accel * dt
        self._v += max(-dv, min(dv, want_v - self._v))
        self._w += max(-dw, min(dw, want_w - self._w))
        w = self.world
        with self._lock:
            yaw = wrap(w.yaw + self._w * dt)
            nx = w.x + self._v * dt * math.cos(yaw)
            ny = w.y + self._v * dt * math.sin(yaw)
            radius = w.settings.robot_radius
            was = self.bumper
            if self._v != 0.0 and not w.grid.is_free(nx, ny, radius):
                self._v = 0.0
                if not self.bumper:
                    self.bumps += 1
                self.bumper = True
                w.yaw = yaw
            else:
                self.distance += math.dist((w.x, w.y), (nx, ny))
                w.x, w.y, w.yaw = nx, ny, yaw
                # Released once the robot can move ahead again.
                ahead = (w.x + 0.03 * math.cos(yaw), w.y + 0.03 * math.sin(yaw))
                if self.bumper and w.grid.is_free(*ahead, radius):
                    self.bumper = False
        return was != self.bumper

    def _publish_odom(self) -> None:
        w = self.world
        with self._lock:
            self._seq += 1
            odom = Odometry(
                x=w.x,
                y=w.y,
                yaw=w.yaw,
                linear=self._v,
                angular=self._w,
                t=time.time(),
                seq=self._seq,
            )
        with contextlib.suppress(zenoh.ZError):  # closing
            self._odom_pub.put(odom.encode())

    def pose(self) -> tuple[float, float, float]:
        with self._lock:
            return (self.world.x, self.world.y, self.world.yaw)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        undeclare(*self._entities)

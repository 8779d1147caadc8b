"""The base driver contract: what a real robot's mobile base serves, and its client.

A consumer base (a robot vacuum, a TurtleBot, a Nav2 stack) takes continuous
commands and reports where it is; it does not move in 15° turns. The contract,
all under ``<namespace>/<robot_id>/base/`` and JSON like every other payload:

- ``base/cmd_vel`` (the robot app puts, the driver subscribes):
  :class:`VelocityCommand` — forward speed (m/s) and turn rate (rad/s). The driver
  stops the wheels when no command arrived for ``deadman_s`` (a dead or hung app
  never leaves the robot driving).
- ``base/odom`` (the driver publishes, at least 10 Hz): :class:`Odometry` — the
  pose in the map frame (x, y in metres, yaw in radians), speeds, time, sequence.
- ``base/safety`` (the driver publishes on every change and at least every
  second): :class:`BaseSafety` — bumper and cliff. While either is set the driver
  refuses to drive forward on its own; the app backs off and replans.
- ``base/info`` (a queryable): :class:`BaseInfo` — radius, speed limits, deadman.
- liveliness token ``alive/base``.

``docs/robot-driver.md`` is the guide for writing a driver. The four payloads are
typed messages of :mod:`interfaces.messages` (JSON Schemas in ``docs/schemas``).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable

import zenoh

from interfaces.keys import Keys
from interfaces.messages import (
    BaseInfo,
    BaseSafety,
    Odometry,
    SchemaError,
    VelocityCommand,
    decode,
)
from interfaces.session import JSON, DropCounter, payload_bytes, safe_handler, undeclare

__all__ = [
    "BaseDriverClient",
    "BaseInfo",
    "BaseSafety",
    "BaseUnavailable",
    "Odometry",
    "VelocityCommand",
    "check_command",
]


def check_command(cmd: VelocityCommand, info: BaseInfo) -> VelocityCommand:
    """The command clipped to the base's limits; a non-finite speed is a :class:`SchemaError`."""
    if not (math.isfinite(cmd.linear) and math.isfinite(cmd.angular)):
        raise SchemaError("base_cmd_vel/1: speeds must be finite")
    lin = max(-info.max_linear, min(info.max_linear, cmd.linear))
    ang = max(-info.max_angular, min(info.max_angular, cmd.angular))
    return cmd.model_copy(update={"linear": lin, "angular": ang})


class BaseUnavailable(RuntimeError):
    """No base driver answered, or its odometry stopped."""


class BaseDriverClient:
    """The app's side of the contract: send speeds, read the latest odometry and safety."""

    def __init__(self, session: zenoh.Session, keys: Keys, timeout_s: float = 2.0) -> None:
        self.session = session
        self.keys = keys
        self.timeout_s = timeout_s
        self.dropped = DropCounter()
        self._lock = threading.Condition()
        self._odom: Odometry | None = None
        self._odom_at = 0.0  # monotonic time of the last odometry received
        self._safety: BaseSafety | None = None
        self._info: BaseInfo | None = None
        self._seq = 0
        # Called with every odometry message, on Zenoh's thread: keep them quick.
        self.listeners: list[Callable[[Odometry], None]] = []
        self._pub = session.declare_publisher(keys.base_cmd_vel, encoding=JSON)
        self._entities: list[object] = [
            self._pub,
            session.declare_subscriber(
                keys.base_odom,
                zenoh.handlers.Callback(
                    safe_handler(
                        lambda s: decode(Odometry, payload_bytes(s)),
                        self._on_odom,
                        "base odometry",
                        self.dropped,
                    ),
                    indirect=False,
                ),
            ),
            session.declare_subscriber(
                keys.base_safety,
                zenoh.handlers.Callback(
                    safe_handler(
                        lambda s: decode(BaseSafety, payload_bytes(s)),
                        self._on_safety,
                        "base safety",
                        self.dropped,
                    ),
                    indirect=False,
                ),
            ),
        ]

    def _on_odom(self, odom: Odometry) -> None:
        if not all(math.isfinite(v) for v in (odom.x, odom.y, odom.yaw)):
            self.dropped.add("base_odom/1: non-finite pose")
            return
        with self._lock:
            self._odom, self._odom_at = odom, time.monotonic()
            self._lock.notify_all()
        for listener in self.listeners:
            listener(odom)

    def _on_safety(self, safety: BaseSafety) -> None:
        with self._lock:
            self._safety = safety

    def info(self) -> BaseInfo:
        if self._info is None:
            for reply in self.session.get(self.keys.base_info, timeout=self.timeout_s):
                if reply.ok is not None:
                    self._info = decode(BaseInfo, payload_bytes(reply.ok))
                    break
            else:
                raise BaseUnavailable(
                    f"no base driver answered on {self.keys.base_info} within {self.timeout_s} s"
                )
        return self._info

    def odom(self, max_age_s: float | None = None) -> Odometry:
        """The latest odometry; :class:`BaseUnavailable` when none came within ``max_age_s``."""
        limit = self.timeout_s if max_age_s is None else max_age_s
        with self._lock:
            if self._odom is None or time.monotonic() - self._odom_at > limit:
                self._lock.wait_for(
                    lambda: self._odom is not None and time.monotonic() - self._odom_at <= limit,
                    timeout=limit,
                )
            if self._odom is None or time.monotonic() - self._odom_at > limit:
                raise BaseUnavailable(f"no odometry on {self.keys.base_odom} for {limit:.1f} s")
            return self._odom

    def fresh(self, max_age_s: float) -> bool:
        """Whether odometry arrived within ``max_age_s`` (never blocks)."""
        with self._lock:
            return self._odom is not None and time.monotonic() - self._odom_at <= max_age_s

    def wait_newer(self, seq: int, timeout_s: float) -> Odometry | None:
        """The first odometry with a sequence number above ``seq`` (None on timeout)."""
        with self._lock:
            self._lock.wait_for(
                lambda: self._odom is not None and self._odom.seq != seq, timeout=timeout_s
            )
            return self._odom if self._odom is not None and self._odom.seq != seq else None

    def safety(self) -> BaseSafety | None:
        with self._lock:
            return self._safety

    def send(self, linear: float, angular: float) -> None:
        self._seq += 1
        cmd = VelocityCommand(linear=float(linear), angular=float(angular), t=time.time())
        self._pub.put(cmd.model_copy(update={"seq": self._seq}).encode())

    def stop(self) -> None:
        # A closing session cannot send: the driver's deadman stops the base then.
        with contextlib.suppress(zenoh.ZError):
            self.send(0.0, 0.0)

    def close(self) -> None:
        self.stop()
        undeclare(*self._entities)

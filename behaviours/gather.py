"""The gather branch: Zenoh → blackboard, the only copy of middleware data per tick.

Each leaf subscribes in ``setup()``; its Zenoh callback only fills a
lock-guarded cache (malformed messages are logged and dropped there), and
``update()`` copies the cache to the blackboard, so every decision in a tick
sees the same data.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import py_trees
import zenoh
from py_trees.common import Access, Status

from behaviours.context import Liveliness, TreeContext
from behaviours.state import SENSORS_ALIVE, SENSORS_GENERATIONS, SENSORS_HEALTH, SENSORS_POSE
from interfaces.keys import Keys
from interfaces.messages import Health, Message, Pose, decode
from interfaces.session import (
    DropCounter,
    on_zenoh_thread,
    payload_bytes,
    safe_handler,
    undeclare,
)

M = TypeVar("M", bound=Message)


MAX_COMPONENTS = 64  # health states kept, one per component


class ToBlackboard(py_trees.behaviour.Behaviour, Generic[M]):
    """Copies the newest message on a key to a blackboard variable.

    ``wakes``: whether a message should tick the tree at once. Poses arrive with
    every step and only matter at the next decision, so they do not.
    """

    def __init__(
        self,
        name: str,
        key_of: Callable[[Keys], str],
        schema: type[M],
        bb_key: str,
        wakes: bool = True,
    ) -> None:
        super().__init__(name)
        self.wakes = wakes
        self.key_of = key_of
        self.schema = schema
        self.bb_key = bb_key
        self.bb = self.attach_blackboard_client(name=name)
        self.bb.register_key(key=bb_key, access=Access.WRITE)
        self.dropped = DropCounter()
        self._lock = threading.Lock()
        self._latest: M | None = None
        self._sub: zenoh.Subscriber[None] | None = None
        self._wake: threading.Event | None = None

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self._wake = context.wake
        self._sub = context.session.declare_subscriber(
            self.key_of(context.keys),
            on_zenoh_thread(
                safe_handler(
                    lambda s: decode(self.schema, payload_bytes(s)),
                    self._on_message,
                    self.name,
                    self.dropped,
                )
            ),
        )

    def _on_message(self, msg: M) -> None:
        with self._lock:
            self._latest = msg
        if self.wakes and self._wake is not None:
            self._wake.set()

    def update(self) -> Status:
        with self._lock:
            latest = self._latest
        if latest is not None:
            self.bb.set(self.bb_key, latest)
        return Status.SUCCESS

    def shutdown(self) -> None:
        if self._sub is not None:
            undeclare(self._sub)
            self._sub = None


class HealthToBlackboard(py_trees.behaviour.Behaviour):
    """The newest Health message of every component, as ``{component: Health}``.

    A state expires ``expiry_s`` after it arrived (components repeat theirs
    every couple of seconds): one stray "deaf" cannot stop the robot listening
    for good. Arrival is timed here, not by the message's own clock.
    """

    def __init__(self, name: str = "Health2BB") -> None:
        super().__init__(name)
        self.bb = self.attach_blackboard_client(name=name)
        self.bb.register_key(key=SENSORS_HEALTH, access=Access.WRITE)
        self.dropped = DropCounter()
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[float, Health]] = {}
        self._sub: zenoh.Subscriber[None] | None = None
        self._wake: threading.Event | None = None
        self.expiry_s = 6.0

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self._wake = context.wake
        self.expiry_s = context.settings.health_expiry_s
        self._sub = context.session.declare_subscriber(
            context.keys.health_all,
            on_zenoh_thread(
                safe_handler(
                    lambda s: decode(Health, payload_bytes(s)),
                    self._on_message,
                    self.name,
                    self.dropped,
                )
            ),
        )

    def _on_message(self, msg: Health) -> None:
        with self._lock:
            # Component names come off the wire: a flood of new ones must not grow the map.
            if msg.component not in self._latest and len(self._latest) >= MAX_COMPONENTS:
                self.dropped.add(f"health from a {MAX_COMPONENTS + 1}th component")
                return
            self._latest[msg.component] = (time.monotonic(), msg)
        if self._wake is not None:
            self._wake.set()

    def update(self) -> Status:
        now = time.monotonic()
        with self._lock:
            for c in [c for c, (t, _) in self._latest.items() if now - t > self.expiry_s]:
                del self._latest[c]
            snapshot = {c: h for c, (_, h) in self._latest.items()}
        self.bb.set(SENSORS_HEALTH, snapshot)
        return Status.SUCCESS

    def shutdown(self) -> None:
        if self._sub is not None:
            undeclare(self._sub)
            self._sub = None


# Components the tree uses: perception (``listen``), the skills, the world model, and
# the backend where one holds a token (the simulator; a robot's skills drive its base).
WATCHED = ("listen", "navigate", "scan", "verify", "alert", "world_model", "backend")


class AliveToBlackboard(py_trees.behaviour.Behaviour):
    """Whether each watched component holds its liveliness token: ``{component: bool}``,
    for those seen since the tree started (a robot has no ``backend`` token); and how
    often each token appeared (``{component: int}``: a restart is a later generation).

    ``listen`` is perception's token: while it is gone the robot cannot hear.
    """

    def __init__(self, name: str = "Alive2BB", components: tuple[str, ...] = WATCHED) -> None:
        super().__init__(name)
        self.components = components
        self.bb = self.attach_blackboard_client(name=name)
        self.bb.register_key(key=SENSORS_ALIVE, access=Access.WRITE)
        self.bb.register_key(key=SENSORS_GENERATIONS, access=Access.WRITE)
        self._watches: list[Liveliness] = []

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self._watches = [context.watch(c) for c in self.components]

    def update(self) -> Status:
        seen = [w for w in self._watches if w.generation > 0]
        self.bb.set(SENSORS_ALIVE, {w.component: w.alive for w in seen})
        self.bb.set(SENSORS_GENERATIONS, {w.component: w.generation for w in seen})
        return Status.SUCCESS


def create_gather() -> py_trees.behaviour.Behaviour:
    """The audio event is not gathered here: it reaches the blackboard once, with the
    listen result that carries it."""
    gather = py_trees.composites.Sequence("Gather", memory=False)
    gather.add_children(
        [
            ToBlackboard("Pose2BB", lambda k: k.pose, Pose, SENSORS_POSE, wakes=False),
            HealthToBlackboard(),
            AliveToBlackboard(),
        ]
    )
    return gather

"""The tree runner: setup, the tick loop, snapshots, shutdown.

py_trees' own ``tick_tock`` sleeps a fixed period; here the loop also wakes
as soon as a skill result or a message the tree waits on arrives, so a
simulated episode runs as fast as its skills do while a real robot still
ticks at ``tick_hz`` at least.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import py_trees
import zenoh

from behaviours.actions import ReportDeaf, WorldQuery
from behaviours.base import SkillAction
from behaviours.context import TreeContext
from behaviours.state import INCIDENT, OUTCOME, Incident
from behaviours.tree import create_root, init_blackboard
from interfaces.messages import Outcome, TreeSnapshot
from interfaces.session import JSON, undeclare

log = logging.getLogger(__name__)


class TreeRunner:
    def __init__(
        self, context: TreeContext, root: py_trees.behaviour.Behaviour | None = None
    ) -> None:
        self.context = context
        py_trees.blackboard.Blackboard.clear()
        init_blackboard()
        self.root = root if root is not None else create_root(context.settings)
        self.tree = py_trees.trees.BehaviourTree(self.root)
        self.bb = py_trees.blackboard.Client(name="runner")
        self.bb.register_key(key=OUTCOME, access=py_trees.common.Access.READ)
        self.bb.register_key(key=INCIDENT, access=py_trees.common.Access.READ)
        self._snapshot_pub = context.session.declare_publisher(
            context.keys.tree_snapshot, encoding=JSON
        )
        self.ticks = 0
        # Tick periods slept out with nothing arriving, by the behaviour waited on.
        self.idle_waits: list[str] = []

    def setup(self) -> None:
        """Connect every behaviour; raises if a skill or service is not alive in time."""
        self.tree.setup(timeout=self.context.settings.setup_timeout_s * 4, context=self.context)

    @property
    def outcome(self) -> Outcome | None:
        value: Outcome | None = self.bb.get(OUTCOME)
        return value

    @property
    def incident(self) -> Incident:
        value: Incident = self.bb.get(INCIDENT)
        return value

    def tick(self) -> None:
        self.context.wake.clear()
        # The root's own tick: BehaviourTree.tick also walks the whole tree for
        # visitors after every tick, and this runner declares none.
        for _ in self.root.tick():
            pass
        self.tree.count += 1
        self.ticks += 1
        every = self.context.settings.snapshot_every_ticks
        if every > 0 and self.ticks % every == 0:
            self.publish_snapshot()

    def publish_snapshot(self) -> None:
        # Rendering the tree costs more than a tick: only when someone watches.
        if not self._snapshot_pub.matching_status.matching:  # type: ignore[attr-defined]
            return
        statuses = {b.name: b.status.value for b in self.root.iterate()}
        snap = TreeSnapshot(
            tick=self.ticks,
            t=time.time(),
            ascii=py_trees.display.unicode_tree(self.root, show_status=True),
            statuses=statuses,
        )
        try:
            self._snapshot_pub.put(snap.encode())
        except zenoh.ZError:
            log.debug("snapshot not published: session closing")

    def waiting(self) -> bool:
        """Whether the tree waits on the world (a goal, a query, idling) rather than on itself.

        A decorator that turns a finished leg into RUNNING ("keep driving")
        needs another tick at once; sleeping out the period there would cost
        a tick period per leg for nothing.
        """
        tip = self.root.tip()
        if tip is None:
            return True
        # py_trees' tip follows a composite's last child even when it has finished.
        return tip.status == py_trees.common.Status.RUNNING and isinstance(
            tip, (SkillAction, WorldQuery, ReportDeaf, py_trees.behaviours.Running)
        )

    def run(
        self,
        until: Callable[[TreeRunner], bool] | None = None,
        max_wall_s: float | None = None,
        stop: Callable[[], bool] | None = None,
    ) -> Outcome | None:
        """Tick until ``until(self)`` holds, ``stop()`` says so, or ``max_wall_s`` passes."""
        period = 1.0 / self.context.settings.tick_hz
        end = time.monotonic() + max_wall_s if max_wall_s is not None else None
        while True:
            self.tick()
            if until is not None and until(self):
                break
            if stop is not None and stop():
                break
            if end is not None and time.monotonic() > end:
                log.warning("tree stopped after %.1f s without an outcome", max_wall_s)
                break
            if self.waiting() and not self.context.wake.wait(period):
                self.idle_waits.append(type(self.root.tip()).__name__)
        return self.outcome

    def run_incident(self, max_wall_s: float = 120.0) -> Outcome | None:
        """Tick until the first outcome is reported (demo, tests, benchmark episodes)."""
        return self.run(until=lambda r: r.outcome is not None, max_wall_s=max_wall_s)

    def shutdown(self) -> None:
        self.tree.interrupt()
        self.tree.shutdown()
        undeclare(self._snapshot_pub)

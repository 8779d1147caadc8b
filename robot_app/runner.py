"""The tree runner: setup, the tick loop, snapshots, liveliness, resuming, shutdown.

Each tick is py_trees' own ``BehaviourTree.tick``, so visitors and tick
handlers run: a ``SnapshotVisitor`` notes when the ticked path or a status
changed, and a post-tick handler then publishes ``tree/snapshot`` (only while
someone subscribes: rendering costs more than a tick) and persists the open
incident. py_trees' ``tick_tock`` sleeps a fixed period; here the loop also
wakes as soon as a skill result or a message the tree waits on arrives, so a
simulated episode runs as fast as its skills do while a real robot still ticks
at ``tick_hz`` at least.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path

import py_trees
import zenoh

from behaviours.actions import ReportDeaf, WorldQuery
from behaviours.base import SkillAction
from behaviours.context import TreeContext
from behaviours.persist import IncidentStore
from behaviours.state import (
    CANDIDATE,
    OUTCOME,
    REPORT,
    SEARCH,
    SENSORS_POSE,
    TIMELINE,
    TRIGGER,
    IncidentView,
)
from behaviours.tree import create_root, init_blackboard
from interfaces.messages import Outcome, TreeSnapshot
from interfaces.session import JSON, undeclare

log = logging.getLogger(__name__)


class TreeRunner:
    """Ticks one tree. ``state_dir``: where the open incident is kept, so a restarted
    tree resumes it (None: not kept)."""

    def __init__(
        self,
        context: TreeContext,
        root: py_trees.behaviour.Behaviour | None = None,
        state_dir: Path | str | None = None,
    ) -> None:
        self.context = context
        py_trees.blackboard.Blackboard.clear()
        init_blackboard()
        self.store = IncidentStore(Path(state_dir).expanduser()) if state_dir else None
        if self.store is not None:
            self.resumed = self.store.restore()
        else:
            self.resumed = False
        self.root = root if root is not None else create_root(context.settings)
        self.tree = py_trees.trees.BehaviourTree(self.root)
        self.snapshot = py_trees.visitors.SnapshotVisitor()
        self.tree.visitors.append(self.snapshot)
        self.tree.add_post_tick_handler(self._after_tick)
        self.bb = py_trees.blackboard.Client(name="runner")
        for key in (OUTCOME, TRIGGER, SEARCH, CANDIDATE, REPORT, TIMELINE, SENSORS_POSE):
            self.bb.register_key(key=key, access=py_trees.common.Access.READ)
        self._snapshot_pub = context.session.declare_publisher(
            context.keys.tree_snapshot, encoding=JSON
        )
        self._token: zenoh.LivelinessToken | None = None
        # Tick periods slept out with nothing arriving, by the behaviour waited on.
        self.idle_waits: list[str] = []

    @property
    def ticks(self) -> int:
        return self.tree.count

    def setup(self) -> None:
        """Connect every behaviour; raises if a skill or service is not alive in time.

        Then the tree's own liveliness token: monitors (and skills' deadmen) see it go.
        """
        self.tree.setup(timeout=self.context.settings.setup_timeout_s * 4, context=self.context)
        self._token = self.context.session.liveliness().declare_token(
            self.context.keys.alive("tree")
        )

    @property
    def outcome(self) -> Outcome | None:
        value: Outcome | None = self.bb.get(OUTCOME)
        return value

    @property
    def incident(self) -> IncidentView:
        """Every incident record at once (the demo's timeline, tests)."""
        return IncidentView(
            trigger=self.bb.get(TRIGGER),
            search=self.bb.get(SEARCH),
            candidate=self.bb.get(CANDIDATE),
            report=self.bb.get(REPORT),
            timeline=self.bb.get(TIMELINE).entries,
            pose=self.bb.get(SENSORS_POSE) if self.bb.exists(SENSORS_POSE) else None,
        )

    def tick(self) -> None:
        self.context.wake.clear()
        self.tree.tick()

    def _after_tick(self, tree: py_trees.trees.BehaviourTree) -> None:
        if self.snapshot.changed:
            self.publish_snapshot()
            if self.store is not None:
                self.store.save()

    def publish_snapshot(self) -> None:
        # Rendering the tree costs more than a tick: only when someone watches.
        if not self._snapshot_pub.matching_status.matching:  # type: ignore[attr-defined]
            return
        statuses = {b.name: b.status.value for b in self.root.iterate()}
        snap = TreeSnapshot(
            self.ticks,
            time.time(),
            py_trees.display.unicode_tree(
                self.root,
                show_status=True,
                visited=self.snapshot.visited,
                previously_visited=self.snapshot.previously_visited,
            ),
            statuses,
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
        """Stop: cancel every goal in flight (a navigate goal must not keep driving),
        then undeclare. The open incident stays in the state directory."""
        self.tree.interrupt()
        for node in self.root.iterate():
            if isinstance(node, SkillAction):
                node.cancel()
        self.tree.shutdown()
        undeclare(*(e for e in (self._snapshot_pub, self._token) if e is not None))
        self._token = None

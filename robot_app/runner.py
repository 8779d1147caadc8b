"""The tree runner: setup, the tick loop, snapshots, liveliness, resuming, shutdown.

Each tick is py_trees' own ``BehaviourTree.tick``, so visitors and tick
handlers run: while someone subscribes to ``tree/snapshot`` a
``SnapshotVisitor`` rides along and, when the ticked path or a status changed,
a post-tick handler publishes the tree with its statuses (nobody watching: no
visitor, no rendering, which costs more than a tick). Another post-tick
handler persists the open incident.

py_trees' ``tick_tock`` sleeps a fixed period; here the loop also wakes as
soon as a skill result or a message the tree waits on arrives, so a simulated
episode runs as fast as its skills do while a real robot still ticks at
``tick_hz`` at least.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import py_trees
import zenoh

from behaviours.actions import HoldDeaf, WaitForComponent, WorldQuery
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
from interfaces.session import JSON, on_zenoh_thread, undeclare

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
        self.tree.add_pre_tick_handler(self._before_tick)
        self.tree.add_post_tick_handler(self._after_tick)
        self.bb = py_trees.blackboard.Client(name="runner")
        for key in (OUTCOME, TRIGGER, SEARCH, CANDIDATE, REPORT, TIMELINE, SENSORS_POSE):
            self.bb.register_key(key=key, access=py_trees.common.Access.READ)
        self._snapshot_pub = context.session.declare_publisher(
            context.keys.tree_snapshot, encoding=JSON
        )
        # Set by Zenoh when a subscriber of tree/snapshot comes or goes; applied between ticks.
        self._watched = threading.Event()
        self._matching = self._snapshot_pub.declare_matching_listener(
            on_zenoh_thread(self._on_matching)
        )
        if self._snapshot_pub.matching_status.matching:  # type: ignore[attr-defined]
            self._watched.set()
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
        # py_trees enforces its timeout with a signal, which only the main thread may
        # install; elsewhere (a Dask worker's task thread) every node's own setup is
        # bounded by setup_timeout_s anyway.
        timeout = (
            self.context.settings.setup_timeout_s * 4
            if threading.current_thread() is threading.main_thread()
            else py_trees.common.Duration.INFINITE
        )
        self.tree.setup(timeout=timeout, context=self.context)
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

    @property
    def active(self) -> bool:
        """Whether an incident is open."""
        return self.bb.get(TRIGGER) is not None

    def tick(self) -> None:
        self.context.wake.clear()
        self.tree.tick()

    def _on_matching(self, status: Any) -> None:
        if status.matching:
            self._watched.set()
        else:
            self._watched.clear()

    def _before_tick(self, tree: py_trees.trees.BehaviourTree) -> None:
        watching = self.snapshot in tree.visitors
        if self._watched.is_set() and not watching:
            tree.visitors.append(self.snapshot)
        elif not self._watched.is_set() and watching:
            tree.visitors.remove(self.snapshot)

    def _after_tick(self, tree: py_trees.trees.BehaviourTree) -> None:
        if self.snapshot in tree.visitors and self.snapshot.changed:
            # py_trees counts the tick after its post-tick handlers.
            self.publish_snapshot(tree.count + 1)
        if self.store is not None:
            self.store.save()

    def publish_snapshot(self, tick: int) -> None:
        statuses = {b.name: b.status.value for b in self.root.iterate()}
        snap = TreeSnapshot(
            tick=tick,
            t=time.time(),
            ascii=py_trees.display.unicode_tree(
                self.root,
                show_status=True,
                visited=self.snapshot.visited,
                previously_visited=self.snapshot.previously_visited,
            ),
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
            tip,
            (SkillAction, WorldQuery, HoldDeaf, WaitForComponent, py_trees.behaviours.Running),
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
        undeclare(*(e for e in (self._matching, self._snapshot_pub, self._token) if e is not None))
        self._token = None

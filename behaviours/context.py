"""What behaviours get in ``setup()``: one typed context object.

Behaviours hold configuration only until ``setup(context=...)``; the context
carries the Zenoh session, the keys, the tree settings and shared skill
clients, so a tree builds and renders with no middleware at all.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any, TypeVar

import zenoh

from behaviours.settings import TreeSettings
from interfaces.action import ActionClient
from interfaces.keys import Keys
from interfaces.messages import Message, SkillSpec

G = TypeVar("G", bound=Message)
R = TypeVar("R", bound=Message)


@dataclass
class TreeContext:
    session: zenoh.Session
    keys: Keys
    settings: TreeSettings = field(default_factory=TreeSettings)
    # Set by Zenoh callbacks when something the tree waits on arrives: the runner
    # wakes at once instead of sleeping out the tick period.
    wake: threading.Event = field(default_factory=threading.Event)
    _clients: dict[str, ActionClient[Any, Any]] = field(default_factory=dict)

    def client(self, skill: SkillSpec[G, R]) -> ActionClient[G, R]:
        """The one client of ``skill`` that every behaviour using it shares."""
        if skill.name not in self._clients:
            self._clients[skill.name] = ActionClient(self.session, self.keys, skill, wake=self.wake)
        client: ActionClient[G, R] = self._clients[skill.name]
        return client

    def wait_alive(self, component: str, timeout_s: float) -> bool:
        """Whether ``component``'s liveliness token shows up within ``timeout_s``."""
        import time

        key = self.keys.alive(component)
        end = time.monotonic() + timeout_s
        while True:
            replies = self.session.liveliness().get(key, timeout=min(1.0, max(0.05, timeout_s)))
            if any(r.ok is not None for r in replies):
                return True
            if time.monotonic() > end:
                return False
            time.sleep(0.05)

    def close(self) -> None:
        for c in self._clients.values():
            c.close()
        self._clients.clear()

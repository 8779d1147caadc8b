"""What behaviours get in ``setup()``: one typed context object.

Behaviours hold configuration only until ``setup(context=...)``; the context
carries the Zenoh session, the keys, the tree settings and shared skill
clients, so a tree builds and renders with no middleware at all.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import zenoh

from robot_app.config import TreeSettings
from robot_app.keys import Keys
from skills.action import ActionClient


@dataclass
class TreeContext:
    session: zenoh.Session
    keys: Keys
    settings: TreeSettings = field(default_factory=TreeSettings)
    # Set by Zenoh callbacks when something the tree waits on arrives: the runner
    # wakes at once instead of sleeping out the tick period.
    wake: threading.Event = field(default_factory=threading.Event)
    _clients: dict[str, ActionClient] = field(default_factory=dict)

    def client(self, skill: str) -> ActionClient:
        if skill not in self._clients:
            self._clients[skill] = ActionClient(self.session, self.keys, skill, wake=self.wake)
        return self._clients[skill]

    def close(self) -> None:
        for c in self._clients.values():
            c.close()
        self._clients.clear()

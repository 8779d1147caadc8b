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
from interfaces.messages import BackendInfo, Message, SkillSpec, decode
from interfaces.session import on_zenoh_thread, payload_bytes, undeclare
from world_model.maps import GridMap, grid_from_info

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
    _floor: tuple[str, BackendInfo, GridMap] | None = None
    _watches: dict[str, Liveliness] = field(default_factory=dict)

    def floor(self, timeout_s: float = 5.0) -> tuple[BackendInfo, GridMap] | None:
        """The backend's body and maps (decoded once an episode), for the confirming moves
        that choose where to stand; None when the backend does not answer."""
        for reply in self.session.get(self.keys.backend_info, timeout=timeout_s):
            if reply.ok is None:
                break
            info = decode(BackendInfo, payload_bytes(reply.ok))
            if self._floor is None or self._floor[0] != info.episode_id or not info.episode_id:
                self._floor = (info.episode_id, info, grid_from_info(info))
            return self._floor[1], self._floor[2]
        return None

    def client(self, skill: SkillSpec[G, R]) -> ActionClient[G, R]:
        """The one client of ``skill`` that every behaviour using it shares."""
        if skill.name not in self._clients:
            self._clients[skill.name] = ActionClient(self.session, self.keys, skill, wake=self.wake)
        client: ActionClient[G, R] = self._clients[skill.name]
        return client

    def watch(self, component: str) -> Liveliness:
        """One shared watch of ``component``'s liveliness token."""
        if component not in self._watches:
            self._watches[component] = Liveliness(self.session, self.keys, component, self.wake)
        return self._watches[component]

    def close(self) -> None:
        for c in self._clients.values():
            c.close()
        self._clients.clear()
        for w in self._watches.values():
            w.close()
        self._watches.clear()


class Liveliness:
    """Whether a component's liveliness token is there, kept up to date by Zenoh.

    A killed process's token goes within milliseconds, a hung one's when its
    lease expires; either change wakes the tick loop at once. ``generation``
    counts the token's appearances: a restarted component is a later generation.
    """

    def __init__(
        self, session: zenoh.Session, keys: Keys, component: str, wake: threading.Event
    ) -> None:
        self.component = component
        self._alive = threading.Event()
        self._wake = wake
        self._generation = 0
        self._sub = session.liveliness().declare_subscriber(
            keys.alive(component), on_zenoh_thread(self._on_sample), history=True
        )

    @property
    def alive(self) -> bool:
        return self._alive.is_set()

    @property
    def generation(self) -> int:
        """How often the token appeared (0: never seen since the tree started)."""
        return self._generation

    @property
    def gone(self) -> bool:
        """Seen once, and not there now: the component died or hung."""
        return self._generation > 0 and not self._alive.is_set()

    def wait(self, timeout_s: float) -> bool:
        return self._alive.wait(timeout_s)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            # Counted before it shows as alive: a reader seeing it alive sees the new generation.
            self._generation += 1
            self._alive.set()
        else:
            self._alive.clear()
        self._wake.set()

    def close(self) -> None:
        undeclare(self._sub)

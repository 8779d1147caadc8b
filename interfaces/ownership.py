"""Who owns a goal: only its sender may cancel it, and it stops when its sender dies.

A client sends each goal with a small attachment (:class:`GoalOrigin`, ``goal_origin/1``):
the key of the client's liveliness token and a fresh random secret. The goal
query reaches only the skill's queryable, so nobody else learns the secret;
a cancel is obeyed only when it carries it (``goal_cancel/1`` attachment). A
peer that reads goal ids off the feedback cannot cancel someone else's goal.

The server watches the clients' tokens (:class:`ClientWatch`): when the token
of a goal's client goes (its process was killed: milliseconds; hung: when its
Zenoh lease expires) or never shows up, the goal is cancelled — a deadman, so
a robot does not keep driving for a controller that is gone.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections.abc import Callable

import zenoh

from interfaces.keys import Keys
from interfaces.messages import GoalOrigin
from interfaces.session import undeclare

log = logging.getLogger(__name__)


class ClientWatch:
    """The liveliness tokens of action clients, for the deadman on goals.

    ``on_gone(key)`` runs (on Zenoh's thread) when a client's token goes.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        on_gone: Callable[[str], None],
        grace_s: float = 2.0,
    ) -> None:
        self.grace_s = grace_s
        self._on_gone = on_gone
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._gone: set[str] = set()
        self._sub = session.liveliness().declare_subscriber(
            keys.client_alive_all, self._on_sample, history=True
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(key)
                self._gone.discard(key)
                return
            self._alive.discard(key)
            self._gone.add(key)
            if len(self._gone) > 4096:  # bounded: forget the oldest-looking half
                self._gone = set(list(self._gone)[2048:])
        self._on_gone(key)

    def gone(self, origin: GoalOrigin | None, accepted_at: float) -> bool:
        """Whether the client of a goal is gone (or never appeared within the grace)."""
        if origin is None:
            return False
        with self._lock:
            if origin.client in self._alive:
                return False
            if origin.client in self._gone:
                return True
        return time.monotonic() - accepted_at > self.grace_s

    def close(self) -> None:
        undeclare(self._sub)


class ClientToken:
    """A client's own liveliness token, under ``alive/client/<id>``."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.key = keys.client_alive(secrets.token_hex(6))
        self._token = session.liveliness().declare_token(self.key)

    def new_origin(self) -> GoalOrigin:
        return GoalOrigin.new(self.key)

    def close(self) -> None:
        undeclare(self._token)

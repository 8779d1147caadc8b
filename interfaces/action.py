"""One action protocol for every skill, over Zenoh.

    client ── goal (query on skill/<name>/goal) ──► server     reply: accepted / rejected
    client ◄── feedback (skill/<name>/feedback) ─── server
    client ◄── result   (skill/<name>/result)   ─── server     status + typed error code
    client ── cancel    (skill/<name>/cancel)   ──► server

Each server holds a liveliness token at ``alive/<name>``; a client watching it
fails an active goal with ``SERVER_DIED`` as soon as the token goes (a killed
process: milliseconds; a hung one: when its Zenoh lease expires). Every goal
has a deadline after which the client fails it with ``TIMEOUT`` and cancels it.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import zenoh

from interfaces.backend import BackendError
from interfaces.keys import Keys
from interfaces.messages import (
    ErrorCode,
    SchemaError,
    SkillAck,
    SkillCancel,
    SkillFeedback,
    SkillGoal,
    SkillResult,
    decode,
)
from interfaces.ownership import ClientToken, ClientWatch, GoalOrigin
from interfaces.session import (
    JSON,
    DropCounter,
    attachment_bytes,
    declare_queryable,
    on_zenoh_thread,
    payload_bytes,
    safe_handler,
    undeclare,
)

log = logging.getLogger(__name__)


class SkillFailure(Exception):
    """Raised inside a skill to end its goal with a typed error code."""

    def __init__(self, code: str, message: str, data: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.data = data or {}


class GoalContext:
    """What a running goal can do: report progress, notice cancellation."""

    def __init__(
        self, server: ActionServer, goal: SkillGoal, origin: GoalOrigin | None = None
    ) -> None:
        self._server = server
        self.goal = goal
        self.cancel_event = threading.Event()
        self.origin = origin
        self.accepted_at = time.monotonic()

    @property
    def cancelled(self) -> bool:
        if self.cancel_event.is_set() or self._server.stopping:
            return True
        # Deadman: the client that sent the goal is gone.
        if self._server.clients.gone(self.origin, self.accepted_at):
            self.cancel_event.set()
            return True
        return False

    def feedback(self, **data: Any) -> None:
        self._server.publish(
            self._server.keys.skill_feedback(self._server.name),
            SkillFeedback(self.goal.goal_id, data),
        )

    def check(self) -> None:
        """Raise if the goal was cancelled or its deadline passed (call between steps)."""
        if self.cancelled:
            raise SkillFailure(ErrorCode.CANCELLED, "cancelled")
        if time.time() > self.goal.deadline:
            raise SkillFailure(ErrorCode.TIMEOUT, "deadline passed")


Execute = Callable[[SkillGoal, GoalContext], dict[str, Any]]
Validate = Callable[[SkillGoal], str | None]


class ActionServer:
    """Serves one skill: accepts goals, runs them one at a time on a worker thread.

    A new goal pre-empts the running one (it ends ``cancelled``), as a robot
    told to go somewhere else should stop going to the first place.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        name: str,
        execute: Execute,
        validate: Validate | None = None,
    ) -> None:
        self.session = session
        self.keys = keys
        self.name = name
        self._execute = execute
        self._validate = validate
        self.stopping = False
        self._backend_down = False
        self.dropped = DropCounter()
        self._queue: queue.Queue[GoalContext | None] = queue.Queue()
        self._current: GoalContext | None = None
        self._lock = threading.Lock()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._worker = threading.Thread(target=self._run, name=f"skill-{name}", daemon=True)
        self._worker.start()
        # Accepting a goal only validates and queues it: done on Zenoh's thread.
        self._queryable = declare_queryable(
            session, keys.skill_goal(name), self._on_goal, direct=True
        )
        self._cancel_sub = session.declare_subscriber(
            keys.skill_cancel(name),
            safe_handler(
                lambda s: (decode(SkillCancel, payload_bytes(s)), attachment_bytes(s)),
                lambda m: self._on_cancel(*m),
                f"skill {name}",
                self.dropped,
            ),
        )
        self.clients = ClientWatch(session, keys, self._on_client_gone)
        self._token = session.liveliness().declare_token(keys.alive(name))

    @property
    def alive(self) -> bool:
        """Whether the worker that runs goals is still there (for a service watchdog)."""
        return self._worker.is_alive() and not self.stopping

    def publish(self, key: str, msg: SkillFeedback | SkillResult) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(key, encoding=JSON)
        pub.put(msg.encode())

    def _on_goal(self, query: zenoh.Query) -> None:
        try:
            goal = decode(SkillGoal, payload_bytes(query))
        except SchemaError as exc:
            self.dropped.add(str(exc))
            log.warning("skill %s: rejected malformed goal: %s", self.name, exc)
            query.reply(
                query.key_expr, SkillAck("", False, ErrorCode.INVALID_GOAL, str(exc)).encode()
            )
            return
        reason = self._validate(goal) if self._validate else None
        if goal.skill != self.name:
            reason = f"goal for skill {goal.skill!r} sent to {self.name!r}"
        if reason is None and goal.deadline <= time.time():
            reason = "deadline already passed"
        if reason is not None:
            query.reply(
                query.key_expr,
                SkillAck(goal.goal_id, False, ErrorCode.INVALID_GOAL, reason).encode(),
            )
            return
        ctx = GoalContext(self, goal, GoalOrigin.decode(attachment_bytes(query)))
        with self._lock:
            if self._current is not None:
                self._current.cancel_event.set()
        self._queue.put(ctx)
        query.reply(query.key_expr, SkillAck(goal.goal_id, True).encode())

    def _on_cancel(self, msg: SkillCancel, attachment: bytes | None = None) -> None:
        with self._lock:
            ctx = self._current
        if ctx is None or ctx.goal.goal_id != msg.goal_id:
            return
        # Only the goal's sender knows its secret; a goal sent without one can be
        # cancelled by id (clients that predate goal ownership).
        if ctx.origin is not None and not ctx.origin.may_cancel(attachment):
            self.dropped.add("cancel without the goal's token")
            log.warning(
                "skill %s: ignored a cancel of goal %r from not its sender",
                self.name,
                msg.goal_id[:32],
            )
            return
        ctx.cancel_event.set()

    def _on_client_gone(self, client: str) -> None:
        with self._lock:
            ctx = self._current
        if ctx is not None and ctx.origin is not None and ctx.origin.client == client:
            log.warning(
                "skill %s: the client of goal %s went away; stopping it",
                self.name,
                ctx.goal.goal_id,
            )
            ctx.cancel_event.set()

    def _run(self) -> None:
        while True:
            ctx = self._queue.get()
            if ctx is None:
                return
            with self._lock:
                self._current = ctx
            goal = ctx.goal
            try:
                if ctx.cancelled:
                    raise SkillFailure(ErrorCode.CANCELLED, "pre-empted before start")
                data = self._execute(goal, ctx)
                result = SkillResult(goal.goal_id, "succeeded", ErrorCode.OK, "", data)
            except SkillFailure as exc:
                status: Literal["cancelled", "failed"] = (
                    "cancelled" if exc.code == ErrorCode.CANCELLED else "failed"
                )
                result = SkillResult(goal.goal_id, status, exc.code, str(exc), exc.data)
            except BackendError as exc:
                result = self._backend_failed(goal, exc)
            except Exception as exc:  # a bug in a skill must end the goal, not the server
                log.exception("skill %s: goal %s crashed", self.name, goal.goal_id)
                result = SkillResult(
                    goal.goal_id, "failed", ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}"
                )
            if result.code != ErrorCode.BACKEND_ERROR:
                self._backend_down = False
            with self._lock:
                self._current = None
            if not self.stopping:
                self.publish(self.keys.skill_result(self.name), result)

    def _backend_failed(self, goal: SkillGoal, exc: BackendError) -> SkillResult:
        """A dead backend is an expected failure: a typed result, one warning an outage."""
        if not self._backend_down:
            log.warning("skill %s: backend unavailable: %s", self.name, str(exc)[:200])
            self._backend_down = True
        return SkillResult(goal.goal_id, "failed", ErrorCode.BACKEND_ERROR, str(exc)[:200])

    def close(self) -> None:
        self.stopping = True
        self._queue.put(None)
        self._worker.join(timeout=5.0)
        self.clients.close()
        undeclare(*(self._token, self._queryable, self._cancel_sub, *self._pubs.values()))


@dataclass
class GoalHandle:
    goal: SkillGoal
    sent_at: float
    origin: GoalOrigin | None = None
    ack: SkillAck | None = None
    result: SkillResult | None = None
    feedback: list[dict[str, Any]] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.result is not None

    def _finish(self, status: str, code: str, message: str) -> None:
        if self.result is None:
            self.result = SkillResult(self.goal.goal_id, status, code, message)  # type: ignore[arg-type]


class ActionClient:
    """Sends goals to one skill and tracks them; never blocks except in :meth:`wait_for_server`."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        name: str,
        ack_timeout_s: float = 2.0,
        wake: threading.Event | None = None,
    ) -> None:
        self.session = session
        self.keys = keys
        self.name = name
        self.ack_timeout_s = ack_timeout_s
        self.dropped = DropCounter()
        self._lock = threading.Lock()
        self._handles: dict[str, GoalHandle] = {}
        self._alive = threading.Event()
        self._changed = threading.Event()
        # Set on a result, a refusal or a liveliness change so a tick loop can wake at once.
        self._wake = wake
        self._result_sub = session.declare_subscriber(
            keys.skill_result(name),
            on_zenoh_thread(
                safe_handler(
                    lambda s: decode(SkillResult, payload_bytes(s)),
                    self._on_result,
                    f"client {name}",
                    self.dropped,
                )
            ),
        )
        self._feedback_sub = session.declare_subscriber(
            keys.skill_feedback(name),
            on_zenoh_thread(
                safe_handler(
                    lambda s: decode(SkillFeedback, payload_bytes(s)),
                    self._on_feedback,
                    f"client {name}",
                    self.dropped,
                )
            ),
        )
        self._live_sub = session.liveliness().declare_subscriber(
            keys.alive(name), self._on_liveliness, history=True
        )
        # The servers' deadman watches this token; goals carry its key and a cancel secret.
        self._client_token = ClientToken(session, keys)

    @property
    def server_alive(self) -> bool:
        return self._alive.is_set()

    def wait_for_server(self, timeout_s: float) -> bool:
        return self._alive.wait(timeout_s)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._alive.set()
            self._notify()
            return
        self._alive.clear()
        with self._lock:
            for h in self._handles.values():
                h._finish("failed", ErrorCode.SERVER_DIED, f"skill {self.name!r} went away")
        self._notify()

    def _notify(self) -> None:
        self._changed.set()
        if self._wake is not None:
            self._wake.set()

    def _on_result(self, msg: SkillResult) -> None:
        with self._lock:
            h = self._handles.get(msg.goal_id)
            if h is not None and h.result is None:
                h.result = msg
        self._notify()

    def _on_feedback(self, msg: SkillFeedback) -> None:
        with self._lock:
            h = self._handles.get(msg.goal_id)
            if h is not None:
                h.feedback.append(msg.data)

    def send(self, params: dict[str, Any], timeout_s: float) -> GoalHandle:
        goal = SkillGoal(uuid.uuid4().hex[:12], self.name, time.time() + timeout_s, params)
        handle = GoalHandle(goal, time.time(), self._client_token.new_origin())
        with self._lock:
            self._handles[goal.goal_id] = handle
        if not self.server_alive:
            handle._finish(
                "failed", ErrorCode.SERVER_UNAVAILABLE, f"skill {self.name!r} is not running"
            )
            return handle

        def on_reply(reply: zenoh.Reply) -> None:
            try:
                if reply.ok is None:
                    raise SchemaError(f"error reply: {reply.err}")
                ack = decode(SkillAck, payload_bytes(reply.ok))
            except SchemaError as exc:
                log.warning("client %s: bad ack: %s", self.name, exc)
                return
            with self._lock:
                handle.ack = ack
                if not ack.accepted:
                    handle._finish("failed", ack.code or ErrorCode.REJECTED, ack.message)
            # An accepted goal changes nothing the tree acts on: wake only waiters on the ack.
            if ack.accepted:
                self._changed.set()
            else:
                self._notify()

        self.session.get(
            self.keys.skill_goal(self.name),
            on_zenoh_thread(on_reply),
            payload=goal.encode(),
            encoding=JSON,
            attachment=handle.origin.encode() if handle.origin else None,
            timeout=self.ack_timeout_s,
        )
        return handle

    def poll(self, handle: GoalHandle) -> SkillResult | None:
        """The result once there is one; enforces the ack timeout and the deadline."""
        with self._lock:
            if handle.result is None:
                now = time.time()
                if handle.ack is None and now - handle.sent_at > self.ack_timeout_s:
                    handle._finish(
                        "failed",
                        ErrorCode.SERVER_UNAVAILABLE,
                        f"skill {self.name!r} did not answer the goal",
                    )
                elif now > handle.goal.deadline:
                    handle._finish(
                        "failed",
                        ErrorCode.TIMEOUT,
                        f"skill {self.name!r} took longer than its deadline",
                    )
                    self._cancel_locked(handle)
                elif not self._alive.is_set():
                    handle._finish(
                        "failed", ErrorCode.SERVER_DIED, f"skill {self.name!r} went away"
                    )
            result = handle.result
            if result is not None:
                self._handles.pop(handle.goal.goal_id, None)
            return result

    def wait(self, handle: GoalHandle, timeout_s: float | None = None) -> SkillResult:
        """Block until the goal ends (for scripts and tests; behaviours use :meth:`poll`)."""
        end = time.time() + (
            timeout_s if timeout_s is not None else handle.goal.deadline - time.time() + 1.0
        )
        while True:
            result = self.poll(handle)
            if result is not None:
                return result
            if time.time() > end:
                self.cancel(handle)
                return SkillResult(
                    handle.goal.goal_id, "failed", ErrorCode.TIMEOUT, "wait timed out"
                )
            self._changed.wait(0.05)
            self._changed.clear()

    def cancel(self, handle: GoalHandle) -> None:
        with self._lock:
            self._cancel_locked(handle)
            self._handles.pop(handle.goal.goal_id, None)

    def _cancel_locked(self, handle: GoalHandle) -> None:
        # A closing session means the server is going too: nothing left to cancel.
        with contextlib.suppress(zenoh.ZError):
            self.session.put(
                self.keys.skill_cancel(self.name),
                SkillCancel(handle.goal.goal_id).encode(),
                encoding=JSON,
                attachment=handle.origin.cancel_attachment() if handle.origin else None,
            )

    def close(self) -> None:
        undeclare(*(self._result_sub, self._feedback_sub, self._live_sub))
        self._client_token.close()

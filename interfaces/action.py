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
from typing import Any, Generic, Literal, TypeVar

import zenoh

from interfaces.backend import BackendError
from interfaces.keys import Keys
from interfaces.messages import (
    ErrorCode,
    GoalOrigin,
    Message,
    SchemaError,
    SkillAck,
    SkillCancel,
    SkillFeedback,
    SkillGoal,
    SkillResult,
    SkillSpec,
    StepReply,
    decode,
    feedback_type,
    goal_type,
    result_type,
)
from interfaces.ownership import ClientToken, ClientWatch
from interfaces.session import (
    JSON,
    DropCounter,
    RateLimitedLog,
    attachment_bytes,
    declare_queryable,
    on_zenoh_thread,
    payload_bytes,
    safe_handler,
    undeclare,
)
from interfaces.validation import clip, excerpt

log = logging.getLogger(__name__)

G = TypeVar("G", bound=Message)
R = TypeVar("R", bound=Message)


# How long a goal waits for a server's token that is about to be heard (s).
APPEAR_GRACE_S = 0.25


class SkillFailure(Exception):
    """Raised inside a skill to end its goal with a typed error code.

    ``partial``: what the skill got done before failing (e.g. a navigate result with
    the steps taken), sent as the result's ``data``.
    """

    def __init__(self, code: ErrorCode, message: str, partial: Message | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.partial = partial


def refused(reply: StepReply, action: str, partial: Message | None = None) -> SkillFailure:
    """The failure for a step the backend refused: the budget is spent, or something else."""
    code = (
        ErrorCode.BUDGET_EXHAUSTED
        if reply.error == ErrorCode.BUDGET_EXHAUSTED
        else ErrorCode.BACKEND_ERROR
    )
    return SkillFailure(code, f"backend refused {action}: {reply.error}", partial)


class GoalContext:
    """What a running goal can do: report progress, notice cancellation."""

    def __init__(
        self,
        server: ActionServer[Any, Any],
        goal_id: str,
        deadline: float,
        origin: GoalOrigin | None = None,
    ) -> None:
        self._server = server
        self.goal_id = goal_id
        self.deadline = deadline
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

    def feedback(self, data: Message) -> None:
        self._server.publish(
            self._server.keys.skill_feedback(self._server.name),
            feedback_type(type(data))(goal_id=self.goal_id, data=data),
        )

    def check(self) -> None:
        """Raise if the goal was cancelled or its deadline passed (call between steps)."""
        if self.cancelled:
            raise SkillFailure(ErrorCode.CANCELLED, "cancelled")
        if time.time() > self.deadline:
            raise SkillFailure(ErrorCode.TIMEOUT, "deadline passed")


@dataclass
class _Queued(Generic[G]):
    ctx: GoalContext
    params: G


class ActionServer(Generic[G, R]):
    """Serves one skill: accepts goals, runs them one at a time on a worker thread.

    Goals are decoded as ``SkillGoal[spec.goal]`` (a malformed one is answered
    ``INVALID_GOAL`` with one line naming the field); ``execute`` gets the typed
    goal and returns the typed result. A new goal pre-empts the running one (it
    ends ``cancelled``), as a robot told to go somewhere else should stop going to
    the first place.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        spec: SkillSpec[G, R],
        execute: Callable[[G, GoalContext], R],
    ) -> None:
        self.session = session
        self.keys = keys
        self.spec = spec
        self.name = spec.name
        self._goal_type = goal_type(spec.goal)
        self._result_type = result_type(spec.result)
        self._execute = execute
        self.stopping = False
        self._backend_down = False
        self.dropped = DropCounter()
        self._log = RateLimitedLog(log)
        self._queue: queue.Queue[_Queued[G] | None] = queue.Queue()
        self._current: GoalContext | None = None
        self._lock = threading.Lock()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._worker = threading.Thread(target=self._run, name=f"skill-{self.name}", daemon=True)
        self._worker.start()
        # Accepting a goal only validates and queues it: done on Zenoh's thread.
        self._queryable = declare_queryable(
            session, keys.skill_goal(self.name), self._on_goal, direct=True
        )
        self._cancel_sub = session.declare_subscriber(
            keys.skill_cancel(self.name),
            safe_handler(
                lambda s: (decode(SkillCancel, payload_bytes(s)), attachment_bytes(s)),
                lambda m: self._on_cancel(*m),
                f"skill {self.name}",
                self.dropped,
            ),
        )
        self.clients = ClientWatch(session, keys, self._on_client_gone)
        self._token = session.liveliness().declare_token(keys.alive(self.name))

    @property
    def alive(self) -> bool:
        """Whether the worker that runs goals is still there (for a service watchdog)."""
        return self._worker.is_alive() and not self.stopping

    def publish(self, key: str, msg: Message) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(key, encoding=JSON)
        pub.put(msg.encode())

    def _on_goal(self, query: zenoh.Query) -> None:
        try:
            goal = decode(self._goal_type, payload_bytes(query))
        except SchemaError as exc:
            self.dropped.add(str(exc))
            self._log.warning(f"skill {self.name}: rejected malformed goal", str(exc))
            ack = SkillAck(
                goal_id="",
                accepted=False,
                code=ErrorCode.INVALID_GOAL,
                message=clip(str(exc), 1000),
            )
            query.reply(query.key_expr, ack.encode(), encoding=JSON)
            return
        reason = None
        if goal.skill != self.name:
            reason = f"goal for skill {excerpt(goal.skill)} sent to {self.name!r}"
        elif goal.deadline <= time.time():
            reason = "deadline already passed"
        if reason is not None:
            ack = SkillAck(
                goal_id=goal.goal_id, accepted=False, code=ErrorCode.INVALID_GOAL, message=reason
            )
            query.reply(query.key_expr, ack.encode(), encoding=JSON)
            return
        origin = GoalOrigin.from_attachment(attachment_bytes(query))
        ctx = GoalContext(self, goal.goal_id, goal.deadline, origin)
        with self._lock:
            if self._current is not None:
                self._current.cancel_event.set()
        self._queue.put(_Queued(ctx, goal.params))
        query.reply(
            query.key_expr, SkillAck(goal_id=goal.goal_id, accepted=True).encode(), encoding=JSON
        )

    def _on_cancel(self, msg: SkillCancel, attachment: bytes | None = None) -> None:
        with self._lock:
            ctx = self._current
        if ctx is None or ctx.goal_id != msg.goal_id:
            return
        # Only the goal's sender knows its secret; a goal sent without one can be
        # cancelled by id (clients that predate goal ownership).
        if ctx.origin is not None and not ctx.origin.may_cancel(attachment):
            self.dropped.add("cancel without the goal's token")
            self._log.warning(
                f"skill {self.name}: ignored a cancel from not the goal's sender", msg.goal_id
            )
            return
        ctx.cancel_event.set()

    def _on_client_gone(self, client: str) -> None:
        with self._lock:
            ctx = self._current
        if ctx is not None and ctx.origin is not None and ctx.origin.client == client:
            log.warning(
                "skill %s: the client of goal %s went away; stopping it", self.name, ctx.goal_id
            )
            ctx.cancel_event.set()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            ctx = item.ctx
            with self._lock:
                self._current = ctx
            result: SkillResult[R]
            try:
                if ctx.cancelled:
                    raise SkillFailure(ErrorCode.CANCELLED, "pre-empted before start")
                data = self._execute(item.params, ctx)
                result = self._result_type(goal_id=ctx.goal_id, status="succeeded", data=data)
            except SkillFailure as exc:
                status: Literal["cancelled", "failed"] = (
                    "cancelled" if exc.code == ErrorCode.CANCELLED else "failed"
                )
                partial = exc.partial if isinstance(exc.partial, self.spec.result) else None
                result = self._result_type(
                    goal_id=ctx.goal_id,
                    status=status,
                    code=exc.code,
                    message=clip(str(exc), 1000),
                    data=partial,
                )
            except BackendError as exc:
                result = self._backend_failed(ctx.goal_id, exc)
            except Exception as exc:  # a bug in a skill must end the goal, not the server
                log.exception("skill %s: goal %s crashed", self.name, ctx.goal_id)
                result = self._result_type(
                    goal_id=ctx.goal_id,
                    status="failed",
                    code=ErrorCode.INTERNAL,
                    message=clip(f"{type(exc).__name__}: {exc}", 1000),
                )
            if result.code != ErrorCode.BACKEND_ERROR:
                self._backend_down = False
            with self._lock:
                self._current = None
            if not self.stopping:
                self.publish(self.keys.skill_result(self.name), result)

    def _backend_failed(self, goal_id: str, exc: BackendError) -> SkillResult[R]:
        """A dead backend is an expected failure: a typed result, one warning an outage."""
        if not self._backend_down:
            log.warning("skill %s: backend unavailable: %s", self.name, clip(str(exc)))
            self._backend_down = True
        return self._result_type(
            goal_id=goal_id, status="failed", code=ErrorCode.BACKEND_ERROR, message=clip(str(exc))
        )

    def close(self) -> None:
        self.stopping = True
        self._queue.put(None)
        self._worker.join(timeout=5.0)
        self.clients.close()
        undeclare(*(self._token, self._queryable, self._cancel_sub, *self._pubs.values()))


@dataclass
class GoalHandle(Generic[G, R]):
    goal: SkillGoal[G]
    sent_at: float
    origin: GoalOrigin | None = None
    ack: SkillAck | None = None
    result: SkillResult[R] | None = None
    feedback: list[Message] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.result is not None


class ActionClient(Generic[G, R]):
    """Sends goals to one skill and tracks them; never blocks except in :meth:`wait_for_server`."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        spec: SkillSpec[G, R],
        ack_timeout_s: float = 2.0,
        wake: threading.Event | None = None,
    ) -> None:
        self.session = session
        self.keys = keys
        self.spec = spec
        self.name = spec.name
        self._goal_type = goal_type(spec.goal)
        self._result_type = result_type(spec.result)
        self.ack_timeout_s = ack_timeout_s
        self.dropped = DropCounter()
        self._lock = threading.Lock()
        self._handles: dict[str, GoalHandle[G, R]] = {}
        self._alive = threading.Event()
        self._changed = threading.Event()
        # Set on a result, a refusal or a liveliness change so a tick loop can wake at once.
        self._wake = wake
        rtype = self._result_type
        self._result_sub = session.declare_subscriber(
            keys.skill_result(self.name),
            on_zenoh_thread(
                safe_handler(
                    lambda s: decode(rtype, payload_bytes(s)),
                    self._on_result,
                    f"client {self.name}",
                    self.dropped,
                )
            ),
        )
        self._feedback_sub: zenoh.Subscriber[None] | None = None
        if spec.feedback is not None:
            fb_type = feedback_type(spec.feedback)
            self._feedback_sub = session.declare_subscriber(
                keys.skill_feedback(self.name),
                on_zenoh_thread(
                    safe_handler(
                        lambda s: decode(fb_type, payload_bytes(s)),
                        self._on_feedback,
                        f"client {self.name}",
                        self.dropped,
                    )
                ),
            )
        self._live_sub = session.liveliness().declare_subscriber(
            keys.alive(self.name), self._on_liveliness, history=True
        )
        # The servers' deadman watches this token; goals carry its key and a cancel secret.
        self._client_token = ClientToken(session, keys)

    @property
    def server_alive(self) -> bool:
        return self._alive.is_set()

    def wait_for_server(self, timeout_s: float) -> bool:
        return self._alive.wait(timeout_s)

    def _finish(self, handle: GoalHandle[G, R], code: ErrorCode, message: str) -> None:
        """End ``handle`` on the client's side (call with the lock held)."""
        if handle.result is None:
            handle.result = self._result_type(
                goal_id=handle.goal.goal_id, status="failed", code=code, message=message
            )

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._alive.set()
            self._notify()
            return
        self._alive.clear()
        with self._lock:
            for h in self._handles.values():
                self._finish(h, ErrorCode.SERVER_DIED, f"skill {self.name!r} went away")
        self._notify()

    def _notify(self) -> None:
        self._changed.set()
        if self._wake is not None:
            self._wake.set()

    def _on_result(self, msg: SkillResult[R]) -> None:
        with self._lock:
            h = self._handles.get(msg.goal_id)
            if h is not None and h.result is None:
                h.result = msg
        self._notify()

    def _on_feedback(self, msg: SkillFeedback[Any]) -> None:
        with self._lock:
            h = self._handles.get(msg.goal_id)
            if h is not None and len(h.feedback) < 1000:
                h.feedback.append(msg.data)

    def send(self, params: G, timeout_s: float) -> GoalHandle[G, R]:
        goal = self._goal_type(
            goal_id=uuid.uuid4().hex[:12],
            skill=self.name,
            deadline=time.time() + timeout_s,
            params=params,
        )
        handle: GoalHandle[G, R] = GoalHandle(goal, time.time(), self._client_token.new_origin())
        with self._lock:
            self._handles[goal.goal_id] = handle
        # Another subscriber (the tree's component watch) may hear a restarted server's
        # token a moment before this client does: give it that moment before calling
        # the server gone, or the goal fails against a server that is back.
        if not self.server_alive and not self._alive.wait(APPEAR_GRACE_S):
            with self._lock:
                self._finish(
                    handle, ErrorCode.SERVER_UNAVAILABLE, f"skill {self.name!r} is not running"
                )
            return handle

        def on_reply(reply: zenoh.Reply) -> None:
            try:
                if reply.ok is None:
                    err = reply.err.payload.to_string() if reply.err else ""
                    raise SchemaError(f"error reply: {excerpt(err)}")
                ack = decode(SkillAck, payload_bytes(reply.ok))
            except SchemaError as exc:
                log.warning("client %s: bad ack: %s", self.name, exc)
                return
            with self._lock:
                handle.ack = ack
                if not ack.accepted:
                    self._finish(
                        handle,
                        ErrorCode.REJECTED if ack.code == ErrorCode.OK else ack.code,
                        ack.message,
                    )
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

    def poll(self, handle: GoalHandle[G, R]) -> SkillResult[R] | None:
        """The result once there is one; enforces the ack timeout and the deadline."""
        with self._lock:
            if handle.result is None:
                now = time.time()
                if handle.ack is None and now - handle.sent_at > self.ack_timeout_s:
                    self._finish(
                        handle,
                        ErrorCode.SERVER_UNAVAILABLE,
                        f"skill {self.name!r} did not answer the goal",
                    )
                elif now > handle.goal.deadline:
                    self._finish(
                        handle,
                        ErrorCode.TIMEOUT,
                        f"skill {self.name!r} took longer than its deadline",
                    )
                    self._cancel_locked(handle)
                elif not self._alive.is_set():
                    self._finish(handle, ErrorCode.SERVER_DIED, f"skill {self.name!r} went away")
            result = handle.result
            if result is not None:
                self._handles.pop(handle.goal.goal_id, None)
            return result

    def wait(self, handle: GoalHandle[G, R], timeout_s: float | None = None) -> SkillResult[R]:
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
                return self._result_type(
                    goal_id=handle.goal.goal_id,
                    status="failed",
                    code=ErrorCode.TIMEOUT,
                    message="wait timed out",
                )
            self._changed.wait(0.05)
            self._changed.clear()

    def cancel(self, handle: GoalHandle[G, R]) -> None:
        with self._lock:
            self._cancel_locked(handle)
            self._handles.pop(handle.goal.goal_id, None)

    def _cancel_locked(self, handle: GoalHandle[G, R]) -> None:
        # A closing session means the server is going too: nothing left to cancel.
        with contextlib.suppress(zenoh.ZError):
            self.session.put(
                self.keys.skill_cancel(self.name),
                SkillCancel(goal_id=handle.goal.goal_id).encode(),
                encoding=JSON,
                attachment=handle.origin.cancel_attachment() if handle.origin else None,
            )

    def close(self) -> None:
        undeclare(
            *(e for e in (self._result_sub, self._feedback_sub, self._live_sub) if e is not None)
        )
        self._client_token.close()

"""Building blocks: record access, conditions and steps, and the skill-client leaf."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import replace
from typing import Any, ClassVar, Generic, TypeVar

import py_trees
from py_trees.common import Access, Status

from behaviours.context import Liveliness, TreeContext
from behaviours.state import (
    REPORT,
    SENSORS_POSE,
    SKILL_POSE,
    TIMELINE,
    Fault,
    Outage,
    Report,
    Timeline,
    latest_pose,
    skill_code_key,
)
from interfaces.action import ActionClient, GoalHandle
from interfaces.messages import ErrorCode, Message, Pose, SkillResult, SkillSpec
from interfaces.validation import clip

log = logging.getLogger(__name__)

G = TypeVar("G", bound=Message)
R = TypeVar("R", bound=Message)

# Errors after which the response cannot go on: a skill is gone or hung.
FATAL_CODES = (
    ErrorCode.SERVER_DIED,
    ErrorCode.SERVER_UNAVAILABLE,
    ErrorCode.TIMEOUT,
    ErrorCode.INTERNAL,
)
# Of those, the ones that mean the skill went away: while its token is gone the
# response waits for it (an outage) instead of ending the incident.
GONE_CODES = (ErrorCode.SERVER_DIED, ErrorCode.SERVER_UNAVAILABLE)


class RecordBehaviour(py_trees.behaviour.Behaviour):
    """A behaviour that registers each blackboard record it reads or writes.

    ``logs``: whether it appends to the incident's timeline.
    """

    def __init__(
        self,
        name: str,
        reads: Iterable[str] = (),
        writes: Iterable[str] = (),
        logs: bool = False,
    ) -> None:
        super().__init__(name)
        self.bb = self.attach_blackboard_client(name=name)
        for key in reads:
            self.bb.register_key(key=key, access=Access.READ)
        for key in writes:
            self.bb.register_key(key=key, access=Access.WRITE)
        if logs:
            self.bb.register_key(key=TIMELINE, access=Access.WRITE)

    def get(self, key: str) -> Any:
        return self.bb.get(key)

    def get_or(self, key: str, default: Any = None) -> Any:
        try:
            return self.bb.get(key)
        except KeyError:
            return default

    def set(self, key: str, value: Any) -> None:
        self.bb.set(key, value)

    def pose_now(self) -> Pose | None:
        """The robot's pose between goals: the latest skill result's, else the sensors'
        (the behaviour reads ``POSE_KEYS``)."""
        return latest_pose(self.get_or(SKILL_POSE), self.get_or(SENSORS_POSE))

    def log(self, kind: str, **data: Any) -> None:
        timeline: Timeline = self.bb.get(TIMELINE)
        timeline.log(kind, **data)


class Condition(RecordBehaviour):
    """SUCCESS when ``predicate(*records)`` holds, else FAILURE (reads only)."""

    def __init__(self, name: str, predicate: Callable[..., bool], *keys: str) -> None:
        super().__init__(name, reads=keys)
        self.keys = keys
        self.predicate = predicate

    def update(self) -> Status:
        values = [self.get_or(k) for k in self.keys]
        return Status.SUCCESS if self.predicate(*values) else Status.FAILURE


class Step(RecordBehaviour):
    """An instantaneous change to one record: ``record = fn(record)``; always SUCCESS.

    ``note``: an optional timeline entry made from the record before the change
    (and the records named in ``also``, read only).
    """

    def __init__(
        self,
        name: str,
        key: str,
        fn: Callable[[Any], Any],
        note: Callable[..., dict[str, Any] | None] | None = None,
        also: tuple[str, ...] = (),
    ) -> None:
        super().__init__(name, reads=also, writes=(key,), logs=note is not None)
        self.key = key
        self.fn = fn
        self.note = note
        self.also = also

    def update(self) -> Status:
        value = self.get_or(self.key)
        if self.note is not None:
            entry = self.note(value, *(self.get_or(k) for k in self.also))
            if entry is not None:
                self.log(**entry)
        self.set(self.key, self.fn(value))
        return Status.SUCCESS


class SkillAction(RecordBehaviour, Generic[G, R]):
    """A thin client of one skill server (the Nav2 pattern).

    ``setup`` checks the server is alive (failing loudly if not),
    ``initialise`` sends the goal, ``update`` polls without blocking, and
    ``terminate`` cancels the goal when the behaviour is pre-empted. Every
    finished goal leaves its typed code on ``/skills/<skill>/code`` for the
    recovery branches; a fatal code, an outage (the skill, or the backend it
    acts through, went away) or an exhausted step budget goes into the report,
    where the priority branches act on it.
    """

    skill: ClassVar[SkillSpec[Any, Any]]

    def __init__(
        self,
        name: str,
        reads: Iterable[str] = (),
        writes: Iterable[str] = (),
        logs: bool = True,
    ) -> None:
        super().__init__(
            name,
            reads=reads,
            writes=(*writes, REPORT, SKILL_POSE, skill_code_key(self.skill.name)),
            logs=logs,
        )
        self.client: ActionClient[G, R] | None = None
        self.handle: GoalHandle[G, R] | None = None
        self.timeout_s = 30.0
        self._server: Liveliness | None = None
        self._backend: Liveliness | None = None
        # The tokens' generations when the goal was sent: an outage lasts until a later one.
        self._generations = (0, 0)

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self.client = context.client(self.skill)
        self.timeout_s = context.settings.skill_timeout_s
        self._server = context.watch(self.skill.name)
        self._backend = context.watch("backend")
        if not self.client.wait_for_server(context.settings.setup_timeout_s):
            raise RuntimeError(
                f"{self.name}: skill {self.skill.name!r} is not running "
                f"(no liveliness token within {context.settings.setup_timeout_s} s)"
            )

    def goal(self) -> G:
        raise NotImplementedError

    def initialise(self) -> None:
        assert self.client is not None, f"{self.name}: setup() was not called"
        if self._server is not None and self._backend is not None:
            self._generations = (self._server.generation, self._backend.generation)
        self.handle = self.client.send(self.goal(), self.timeout_s)

    def update(self) -> Status:
        assert self.client is not None and self.handle is not None
        result = self.client.poll(self.handle)
        if result is None:
            return Status.RUNNING
        self.handle = None
        self.set(skill_code_key(self.skill.name), result.code)
        done = result.status == "succeeded" and result.data is not None
        self.set(SKILL_POSE, getattr(result.data, "pose", None) if done else None)
        if done:
            assert result.data is not None
            return self.on_success(result.data)
        return self.on_failure(result)

    def on_success(self, data: R) -> Status:
        return Status.SUCCESS

    def outage(self, result: SkillResult[R]) -> Outage | None:
        """The component this failure waits for, if it went away: the skill, or (its
        goal failing with ``BACKEND_ERROR`` while the backend's token is gone) the backend."""
        now = time.time()
        if result.code in GONE_CODES:
            return Outage(self.skill.name, result.code, result.message, now, self._generations[0])
        backend, before = self._backend, self._generations[1]
        if (
            result.code == ErrorCode.BACKEND_ERROR
            and backend is not None
            # gone, or gone and back since the goal was sent
            and (backend.gone or 0 < before < backend.generation)
        ):
            # Only where a backend holds a token (the simulator): a robot's skills act
            # through their own process, and their BACKEND_ERROR is the skill's to handle.
            return Outage("backend", result.code, result.message, now, self._generations[1])
        return None

    def on_failure(self, result: SkillResult[R]) -> Status:
        self.feedback_message = f"{result.code}: {result.message}"
        report: Report = self.get(REPORT)
        outage = self.outage(result)
        if result.code == ErrorCode.BUDGET_EXHAUSTED:
            self.set(REPORT, replace(report, budget_exhausted=True))
        elif outage is not None:
            if report.down is None and report.fault is None:
                self.set(REPORT, replace(report, down=outage))
        elif result.code in FATAL_CODES and report.fault is None:
            self.set(
                REPORT, replace(report, fault=Fault(self.skill.name, result.code, result.message))
            )
        self.log("skill_failed", skill=self.skill.name, code=result.code, message=result.message)
        log.info("%s failed: %s %s", self.name, result.code, clip(result.message))
        return Status.FAILURE

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self.handle is not None and self.client is not None:
            self.client.cancel(self.handle)
        self.handle = None

    def cancel(self) -> None:
        """Cancel the goal in flight, if any (the tree is shutting down)."""
        if self.handle is not None and self.client is not None:
            self.client.cancel(self.handle)
        self.handle = None

"""Building blocks: blackboard access, incident conditions, and the skill-client leaf."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, ClassVar, Generic, TypeVar

import py_trees
from py_trees.common import Access, Status

from behaviours.context import TreeContext
from behaviours.state import INCIDENT, Incident
from interfaces.action import ActionClient, GoalHandle
from interfaces.messages import ErrorCode, Message, SkillResult, SkillSpec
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


class IncidentBehaviour(py_trees.behaviour.Behaviour):
    """A behaviour that reads (and maybe writes) the incident record."""

    def __init__(
        self, name: str, write: bool = False, keys: dict[str, Access] | None = None
    ) -> None:
        super().__init__(name)
        self.bb = self.attach_blackboard_client(name=name)
        self.bb.register_key(key=INCIDENT, access=Access.WRITE if write else Access.READ)
        for key, access in (keys or {}).items():
            self.bb.register_key(key=key, access=access)

    @property
    def incident(self) -> Incident:
        value: Incident = self.bb.get(INCIDENT)
        return value


class Condition(IncidentBehaviour):
    """SUCCESS when ``predicate(incident)`` holds, else FAILURE."""

    def __init__(self, name: str, predicate: Callable[[Incident], bool]) -> None:
        super().__init__(name)
        self.predicate = predicate

    def update(self) -> Status:
        return Status.SUCCESS if self.predicate(self.incident) else Status.FAILURE


class IncidentStep(IncidentBehaviour):
    """An instantaneous change to the incident record; SUCCESS unless ``fn`` returns False."""

    def __init__(self, name: str, fn: Callable[[Incident], bool | None]) -> None:
        super().__init__(name, write=True)
        self.fn = fn

    def update(self) -> Status:
        return Status.FAILURE if self.fn(self.incident) is False else Status.SUCCESS


class SkillAction(IncidentBehaviour, Generic[G, R]):
    """A thin client of one skill server (the Nav2 pattern).

    ``setup`` checks the server is alive (failing loudly if not),
    ``initialise`` sends the goal, ``update`` polls without blocking, and
    ``terminate`` cancels the goal when the behaviour is pre-empted. Failures
    are recorded in the incident with their typed code so that recovery
    branches and the outcome can act on them.
    """

    skill: ClassVar[SkillSpec[Any, Any]]

    def __init__(self, name: str, keys: dict[str, Access] | None = None) -> None:
        super().__init__(name, write=True, keys=keys)
        self.client: ActionClient[G, R] | None = None
        self.handle: GoalHandle[G, R] | None = None
        self.timeout_s = 30.0

    def setup(self, **kwargs: Any) -> None:
        context: TreeContext = kwargs["context"]
        self.client = context.client(self.skill)
        self.timeout_s = context.settings.skill_timeout_s
        if not self.client.wait_for_server(context.settings.setup_timeout_s):
            raise RuntimeError(
                f"{self.name}: skill {self.skill.name!r} is not running "
                f"(no liveliness token within {context.settings.setup_timeout_s} s)"
            )

    def goal(self) -> G:
        raise NotImplementedError

    def initialise(self) -> None:
        assert self.client is not None, f"{self.name}: setup() was not called"
        self.handle = self.client.send(self.goal(), self.timeout_s)

    def update(self) -> Status:
        assert self.client is not None and self.handle is not None
        result = self.client.poll(self.handle)
        if result is None:
            return Status.RUNNING
        self.handle = None
        if result.status == "succeeded" and result.data is not None:
            return self.on_success(result.data)
        return self.on_failure(result)

    def on_success(self, data: R) -> Status:
        return Status.SUCCESS

    def on_failure(self, result: SkillResult[R]) -> Status:
        inc = self.incident
        inc.last_error_code = result.code
        self.feedback_message = f"{result.code}: {result.message}"
        if result.code == ErrorCode.BUDGET_EXHAUSTED:
            inc.budget_exhausted = True
        elif result.code in FATAL_CODES:
            inc.fatal = {"skill": self.skill.name, "code": result.code, "message": result.message}
        inc.log("skill_failed", skill=self.skill.name, code=result.code, message=result.message)
        log.info("%s failed: %s %s", self.name, result.code, clip(result.message))
        return Status.FAILURE

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self.handle is not None and self.client is not None:
            self.client.cancel(self.handle)
        self.handle = None

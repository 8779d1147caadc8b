"""The verify skill: is there an emergency in the robot's view right now?

Two verifiers behind one skill: the VLM (an OpenAI-compatible chat endpoint
with the camera's JPEG) on a real robot, and, in simulation, the simulator's
privileged verifier that reads what is really in view (with modelled errors),
so the benchmark measures search rather than a model that cannot run here.
Either way the result is ``emergency``, ``no_emergency`` or ``unverified`` —
a verifier that cannot answer is never taken as "no".
"""

from __future__ import annotations

import base64
import logging
from typing import Any, Protocol

import zenoh

from interfaces.action import GoalContext, SkillFailure
from interfaces.backend import Backend
from interfaces.keys import Keys
from interfaces.messages import (
    EmergencyClass,
    ErrorCode,
    SimVerdict,
    Verdict,
    VerifyGoal,
    VerifyOutcome,
    VerifyResult,
    decode,
)
from interfaces.session import payload_bytes
from interfaces.validation import clip
from world_model.confirmation import LOOK_REACH_M, looking_at
from world_model.maps import GridMap, grid_from_info

log = logging.getLogger(__name__)


class Verifier(Protocol):
    def verify(self, context: str) -> Verdict: ...


class SimVerifier:
    """Asks the simulator's privileged verifier (``sim/privileged/verify``)."""

    def __init__(self, session: zenoh.Session, keys: Keys, timeout_s: float = 5.0) -> None:
        self.session = session
        self.keys = keys
        self.timeout_s = timeout_s

    def verify(self, context: str) -> Verdict:
        for reply in self.session.get(self.keys.sim_verify, timeout=self.timeout_s):
            if reply.ok is None:
                break
            v = decode(SimVerdict, payload_bytes(reply.ok))
            return Verdict(
                outcome=VerifyOutcome.EMERGENCY if v.emergency else VerifyOutcome.NO_EMERGENCY,
                emergency_class=v.emergency_class,
                confidence=v.confidence,
                reasoning=v.reasoning,
                where=v.where,
            )
        return Verdict(
            outcome=VerifyOutcome.UNVERIFIED,
            reasoning="the simulator's verifier did not answer",
        )


class VlmVerifier:
    """Sends the current camera frame to a VLM (see :mod:`perception.vlm`)."""

    def __init__(self, backend: Backend, client: Any) -> None:
        self.backend = backend
        self.client = client

    def verify(self, context: str) -> Verdict:
        jpeg, _ = self.backend.capture()
        v = self.client.verify([jpeg], context=context)
        try:
            eclass = EmergencyClass(v.emergency_class) if v.emergency_class else None
        except ValueError:
            eclass = EmergencyClass.OTHER
        return Verdict(
            outcome=VerifyOutcome(v.outcome),
            emergency_class=eclass,
            confidence=min(1.0, max(0.0, float(v.confidence))),
            reasoning=v.reasoning[:4096],
        )


class VerifySkill:
    def __init__(
        self,
        backend: Backend,
        verifier: Verifier,
        attach_image: bool = True,
        reach_m: float = LOOK_REACH_M,
    ) -> None:
        self.backend = backend
        self.verifier = verifier
        self.attach_image = attach_image
        self.reach_m = reach_m
        self._grid: tuple[str, GridMap] | None = None

    def looking_at(self, x: float, y: float, yaw: float) -> tuple[str | None, tuple[float, float]]:
        """The room and point the camera looks at: along the heading to a wall or ``reach_m``.

        A VLM says *that* something is wrong, not where; the alert names the
        room in front of the robot, which may differ from the room it is in
        (it saw the person through a door).
        """
        info = self.backend.info()
        if self._grid is None or self._grid[0] != info.episode_id:
            self._grid = (info.episode_id, grid_from_info(info))
        return looking_at(self._grid[1], x, y, yaw, self.reach_m)

    def execute(self, goal: VerifyGoal, ctx: GoalContext) -> VerifyResult:
        ctx.check()
        try:
            verdict = self.verifier.verify(goal.context)
        except Exception as exc:  # an outside service: any failure is "could not verify"
            log.warning("verify: verifier failed: %s", clip(str(exc)))
            verdict = Verdict(
                outcome=VerifyOutcome.UNVERIFIED, reasoning=clip(f"could not verify: {exc}", 1000)
            )
        pose = self.backend.pose()
        room, point = self.looking_at(pose.x, pose.y, pose.yaw)
        image = ""
        # An unverified view keeps its image too: a "could not verify" alert shows it.
        if (
            verdict.outcome in (VerifyOutcome.EMERGENCY, VerifyOutcome.UNVERIFIED)
            and self.attach_image
        ):
            try:
                jpeg, _ = self.backend.capture()
                image = base64.b64encode(jpeg).decode()
            except Exception as exc:  # no image is no reason to lose the verdict
                log.warning("verify: no image for the result: %s", clip(str(exc)))
        where_room = None
        if verdict.where is not None and self._grid is not None:
            where_room = self._grid[1].room_at(*verdict.where)
        result = VerifyResult.of(verdict, pose, room, point, image, where_room)
        if verdict.outcome == VerifyOutcome.UNVERIFIED:
            raise SkillFailure(
                ErrorCode.VERIFY_UNAVAILABLE, verdict.reasoning or "could not verify", result
            )
        return result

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
from interfaces.messages import ErrorCode, SimVerdict, SkillGoal, decode
from interfaces.session import payload_bytes
from world_model.confirmation import LOOK_REACH_M, looking_at
from world_model.maps import GridMap, grid_from_info

log = logging.getLogger(__name__)


class Verifier(Protocol):
    def verify(self, context: str) -> dict[str, Any]: ...


class SimVerifier:
    """Asks the simulator's privileged verifier (``sim/privileged/verify``)."""

    def __init__(self, session: zenoh.Session, keys: Keys, timeout_s: float = 5.0) -> None:
        self.session = session
        self.keys = keys
        self.timeout_s = timeout_s

    def verify(self, context: str) -> dict[str, Any]:
        for reply in self.session.get(self.keys.sim_verify, timeout=self.timeout_s):
            if reply.ok is None:
                break
            v = decode(SimVerdict, payload_bytes(reply.ok))
            return {
                "outcome": "emergency" if v.emergency else "no_emergency",
                "emergency_class": v.emergency_class,
                "confidence": v.confidence,
                "reasoning": v.reasoning,
            }
        return {
            "outcome": "unverified",
            "emergency_class": "",
            "confidence": 0.0,
            "reasoning": "the simulator's verifier did not answer",
        }


class VlmVerifier:
    """Sends the current camera frame to a VLM (see :mod:`perception.vlm`)."""

    def __init__(self, backend: Backend, client: Any) -> None:
        self.backend = backend
        self.client = client

    def verify(self, context: str) -> dict[str, Any]:
        jpeg, _ = self.backend.capture()
        verdict = self.client.verify([jpeg], context=context)
        return {
            "outcome": verdict.outcome,
            "emergency_class": verdict.emergency_class,
            "confidence": verdict.confidence,
            "reasoning": verdict.reasoning,
        }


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

    def execute(self, goal: SkillGoal, ctx: GoalContext) -> dict[str, Any]:
        ctx.check()
        context = str(goal.params.get("context", ""))
        try:
            result = self.verifier.verify(context)
        except Exception as exc:  # an outside service: any failure is "could not verify"
            log.warning("verify: verifier failed: %s", exc)
            result = {
                "outcome": "unverified",
                "emergency_class": "",
                "confidence": 0.0,
                "reasoning": f"could not verify: {exc}",
            }
        pose = self.backend.pose()
        result["pose"] = pose.to_dict()
        room, point = self.looking_at(pose.x, pose.y, pose.yaw)
        result["view_room"], result["view_point"] = room, list(point)
        # An unverified view keeps its image too: a "could not verify" alert shows it.
        if result["outcome"] in ("emergency", "unverified") and self.attach_image:
            try:
                jpeg, _ = self.backend.capture()
                result["image_jpeg_b64"] = base64.b64encode(jpeg).decode()
            except Exception as exc:  # no image is no reason to lose the verdict
                log.warning("verify: no image for the result: %s", exc)
        if result["outcome"] == "unverified":
            raise SkillFailure(
                ErrorCode.VERIFY_UNAVAILABLE, result.get("reasoning", "could not verify"), result
            )
        return result

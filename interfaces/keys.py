"""Every Zenoh key expression the project uses, built in one place.

All keys live under ``<namespace>/<robot_id>/`` (default namespace
``homeemergency``). Nothing else in the code base writes a key literal: ask a
:class:`Keys` instance instead, so a deployment can rename the namespace or run
several robots on one network.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_SEGMENT = re.compile(r"^[A-Za-z0-9_\-]+$")

SKILLS = ("listen", "navigate", "scan", "verify", "alert", "explore")


def _check(segment: str, what: str) -> str:
    if not _SEGMENT.match(segment):
        raise ValueError(f"{what}: {segment!r} may only contain letters, digits, '_' and '-'")
    return segment


@dataclass(frozen=True)
class Keys:
    robot_id: str = "robot"
    namespace: str = "homeemergency"

    def __post_init__(self) -> None:
        _check(self.robot_id, "robot_id")
        for part in self.namespace.split("/"):
            _check(part, "namespace")

    @property
    def root(self) -> str:
        return f"{self.namespace}/{self.robot_id}"

    # sensors and state published by a backend
    @property
    def audio(self) -> str:
        return f"{self.root}/sensor/audio"

    @property
    def camera(self) -> str:
        return f"{self.root}/sensor/camera"

    @property
    def pose(self) -> str:
        return f"{self.root}/state/pose"

    # the backend's command interface (queryables)
    @property
    def backend_step(self) -> str:
        return f"{self.root}/backend/step"

    @property
    def backend_info(self) -> str:
        return f"{self.root}/backend/info"

    @property
    def backend_pose(self) -> str:
        return f"{self.root}/backend/pose"

    @property
    def backend_capture(self) -> str:
        return f"{self.root}/backend/capture"

    # the base driver contract: continuous commands in, odometry and safety out
    @property
    def base_cmd_vel(self) -> str:
        return f"{self.root}/base/cmd_vel"

    @property
    def base_odom(self) -> str:
        return f"{self.root}/base/odom"

    @property
    def base_safety(self) -> str:
        return f"{self.root}/base/safety"

    @property
    def base_info(self) -> str:
        return f"{self.root}/base/info"

    # privileged data only a simulator can give (marked as such in the key)
    @property
    def sim_verify(self) -> str:
        return f"{self.root}/sim/privileged/verify"

    @property
    def sim_semantic(self) -> str:
        """Ground-truth semantic + depth view (a real robot runs an object detector instead)."""
        return f"{self.root}/sim/privileged/semantic"

    # skills: one action protocol
    def skill_goal(self, skill: str) -> str:
        return f"{self.root}/skill/{_check(skill, 'skill')}/goal"

    def skill_feedback(self, skill: str) -> str:
        return f"{self.root}/skill/{_check(skill, 'skill')}/feedback"

    def skill_result(self, skill: str) -> str:
        return f"{self.root}/skill/{_check(skill, 'skill')}/result"

    def skill_cancel(self, skill: str) -> str:
        return f"{self.root}/skill/{_check(skill, 'skill')}/cancel"

    # world model
    @property
    def world_posterior(self) -> str:
        return f"{self.root}/world/posterior"

    @property
    def world_query(self) -> str:
        return f"{self.root}/world/query"

    @property
    def world_observation(self) -> str:
        return f"{self.root}/world/observation"

    # perception output, tree, alerts, health
    @property
    def audio_event(self) -> str:
        return f"{self.root}/event/audio"

    @property
    def tree_snapshot(self) -> str:
        return f"{self.root}/tree/snapshot"

    @property
    def alert(self) -> str:
        return f"{self.root}/alert"

    @property
    def alert_ack(self) -> str:
        return f"{self.root}/alert/ack"

    @property
    def outcome(self) -> str:
        return f"{self.root}/tree/outcome"

    def health(self, component: str) -> str:
        return f"{self.root}/health/{_check(component, 'component')}"

    def alive(self, component: str) -> str:
        """Liveliness token of a component (skills, world model, backend)."""
        return f"{self.root}/alive/{_check(component, 'component')}"

    def client_alive(self, client_id: str) -> str:
        """Liveliness token of an action client: its goals stop when it goes (deadman)."""
        return f"{self.root}/alive/client/{_check(client_id, 'client_id')}"

    @property
    def client_alive_all(self) -> str:
        return f"{self.root}/alive/client/*"

    @property
    def health_all(self) -> str:
        return f"{self.root}/health/*"

    @property
    def alive_all(self) -> str:
        return f"{self.root}/alive/*"

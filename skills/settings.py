"""Settings of the skills: the ``navigation``, ``verify`` and ``alert`` config sections."""

from __future__ import annotations

import typing

from pydantic import Field

from interfaces.validation import Document, StrictBool, StrictFloat, StrictInt

PlannerName = typing.Literal["RRTConnect", "RRTstar", "PRM", "KPIECE1"]


class NavigationSettings(Document):
    planner: PlannerName = "RRTConnect"
    """The OMPL planner."""
    plan_iterations: StrictInt = Field(default=20000, ge=1, le=10_000_000)
    """Planner iterations per plan: a bound that does not depend on the machine's load, so
    the same episode plans the same path on any machine."""
    clearance_margin: StrictFloat = Field(default=0.05, ge=0, le=1, json_schema_extra={"unit": "m"})
    """Plan on the map inflated by the robot radius plus this margin (at the bare radius
    where the margin leaves no way: a gap the robot fits through only just)."""
    seed: StrictInt = Field(default=1, ge=0, le=2**31 - 1)
    """The planner's random seed."""


class VerifySettings(Document):
    backend: typing.Literal["sim", "vlm"] = "sim"
    """``sim``: the simulator's verifier; ``vlm``: an OpenAI-compatible endpoint (the ``vlm``
    section)."""
    timeout_s: StrictFloat = Field(default=20.0, gt=0, le=3600)
    """Waiting for one verification."""


class AlertSettings(Document):
    resend_s: StrictFloat = Field(default=5.0, gt=0, le=86_400)
    """Unacknowledged alerts are published again this often."""
    include_image: StrictBool = True
    """Attach the camera image that confirmed the emergency."""

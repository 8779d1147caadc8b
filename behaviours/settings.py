"""Settings of the behaviour tree (the ``tree`` section of the robot config)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from interfaces.validation import Document, StrictFloat, StrictInt
from world_model.confirmation import ConfirmationPolicy


class TreeSettings(Document):
    """Knobs of the behaviour tree."""

    tick_hz: StrictFloat = Field(default=20.0, gt=0, le=1000)
    """Ticks per second."""
    skill_timeout_s: StrictFloat = Field(default=30.0, gt=0, le=86_400)
    """A skill goal taking longer than this fails with TIMEOUT."""
    setup_timeout_s: StrictFloat = Field(default=5.0, gt=0, le=3600)
    """A skill not alive by then fails the tree's setup loudly."""
    leg_steps: StrictInt = Field(default=12, ge=1, le=10_000)
    """A navigate goal drives at most this many steps, then the tree looks (verify) and goes on."""
    scan_leg_deg: StrictFloat = Field(default=45.0, ge=15, le=360)
    """A 360° scan looks every this many degrees."""
    listen_every_legs: StrictInt = Field(default=3, ge=1, le=10_000)
    """Listen again every this many legs while searching (periodic alarms, calls for help)."""
    confirm_mode: Literal["count", "sequential"] = "sequential"
    """How a candidate emergency is confirmed, the same for the tree and the benchmark's
    baselines: ``count`` (``confirm_views`` agreeing views in a row, stepping closer or
    turning ``confirm_turn_deg`` between them, a "no" drops it) or ``sequential`` (a
    sequential test over the verifier's answers with its error rates as parameters:
    accept, reject or look again from the standpoint that tells most, facing it; see
    docs/benchmark.md)."""
    confirm_views: StrictInt = Field(default=4, ge=1, le=100)
    """``count``: a candidate emergency is raised only after this many positive views from
    different viewpoints."""
    confirm_turn_deg: StrictFloat = Field(default=15.0, ge=0, le=360)
    """``count``: turn between confirming views."""
    unverified_alert_views: StrictInt = Field(default=3, ge=1, le=1000)
    """Views that could not be verified (VLM down, timing out, talking nonsense) before the
    robot raises a "could not verify" alert with its best view."""
    navigate_retries: StrictInt = Field(default=2, ge=0, le=100)
    """Back off and replan this often before skipping a room."""
    skill_retries: StrictInt = Field(default=1, ge=0, le=100)
    """Extra attempts of a failed alert."""
    component_wait_s: StrictFloat = Field(default=60.0, ge=0, le=86_400)
    """A skill, the world model or the backend that went away (its liveliness token gone)
    mid-incident is waited for this long, the response held; back in time, the response
    goes on where it was, else the incident ends "failed"."""
    health_expiry_s: StrictFloat = Field(default=6.0, gt=0, le=3600)
    """A component's health state is forgotten this long after it arrived (they repeat it)."""

    @property
    def confirmation(self) -> ConfirmationPolicy:
        """The policy every confirmation decision of the tree goes through; the benchmark
        gives its baselines the same one."""
        return ConfirmationPolicy(
            mode=self.confirm_mode, views=self.confirm_views, turn_deg=self.confirm_turn_deg
        )

"""Settings of the behaviour tree (the ``tree`` section of the robot config)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TreeSettings:
    """Knobs of the behaviour tree."""

    tick_hz: float = 20.0
    skill_timeout_s: float = 30.0
    setup_timeout_s: float = 5.0
    # A navigate goal drives at most this many steps, then the tree looks (verify) and goes on.
    leg_steps: int = 12
    scan_leg_deg: float = 45.0
    # Listen again every this many legs while searching (periodic alarms, calls for help).
    listen_every_legs: int = 3
    # A candidate emergency is raised only after this many positive views from different viewpoints.
    confirm_views: int = 4
    confirm_turn_deg: float = 15.0
    # Views that could not be verified (VLM down, timing out, talking nonsense) before the
    # robot gives up verifying and raises a "could not verify" alert with its best image.
    unverified_alert_views: int = 3
    navigate_retries: int = 2
    skill_retries: int = 1
    snapshot_every_ticks: int = 10

    def __post_init__(self) -> None:
        if self.tick_hz <= 0:
            raise ValueError(f"tick_hz: expected > 0, got {self.tick_hz}")
        if self.leg_steps < 1:
            raise ValueError(f"leg_steps: expected >= 1, got {self.leg_steps}")
        if self.unverified_alert_views < 1:
            raise ValueError(
                f"unverified_alert_views: expected >= 1, got {self.unverified_alert_views}"
            )
        if self.confirm_views < 1:
            raise ValueError(f"confirm_views: expected >= 1, got {self.confirm_views}")
        if not 15.0 <= self.scan_leg_deg <= 360.0:
            raise ValueError(f"scan_leg_deg: expected 15-360, got {self.scan_leg_deg}")

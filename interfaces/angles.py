"""Angles in radians, wrapped to one interval everywhere."""

from __future__ import annotations

import math


def wrap(angle: float) -> float:
    """Wrap to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi

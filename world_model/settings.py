"""Settings of the source-room inference (the ``inference`` section of the robot config)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class InferenceSettings:
    """The source-room inference: a named preset plus field overrides.

    Presets and fields are those of ``world_model.inference_options``; ``paper``
    is the research's settings.
    """

    preset: str = "default"
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from world_model.inference_options import preset

        base = preset(self.preset)
        if self.options:
            dataclasses.replace(base, **self.options)

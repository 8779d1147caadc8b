"""Settings of the source-room inference (the ``inference`` section of the robot config)."""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

import pydantic
from pydantic import Field

from interfaces.validation import (
    Document,
    StrictBool,
    StrictFloat,
    StrictInt,
    StrictStr,
    error_line,
)
from world_model.inference_options import InferenceOptions, preset

_STRICT: dict[Any, Any] = {float: StrictFloat, int: StrictInt, bool: StrictBool, str: StrictStr}


def _overrides_model() -> type[Document]:
    """A document model of every :class:`InferenceOptions` field, each optional."""
    hints = typing.get_type_hints(InferenceOptions)
    fields: dict[str, Any] = {
        f.name: (_STRICT.get(hints[f.name], hints[f.name]) | None, None)
        for f in dataclasses.fields(InferenceOptions)
    }
    model: type[Document] = pydantic.create_model("InferenceOverrides", __base__=Document, **fields)
    return model


InferenceOverrides = _overrides_model()


def _options_schema(schema: dict[str, Any]) -> None:
    """Document the overrides' keys in the JSON Schema although the field is a plain dict."""
    overrides = InferenceOverrides.model_json_schema()
    schema.pop("additionalProperties", None)
    schema["properties"] = overrides["properties"]
    schema["additionalProperties"] = False


class InferenceSettings(Document):
    """The source-room inference: a named preset plus field overrides.

    Presets and fields are those of ``world_model.inference_options``; ``paper``
    is the research's settings.
    """

    preset: StrictStr = "default"
    """default (= object-views, measured best) | paper | no-direction | no-label |
    soft-direction | coverage | expected-time | all | expected-steps | partial-scan |
    glimpses | search | object-views."""
    options: dict[StrictStr, Any] = Field(default_factory=dict, json_schema_extra=_options_schema)
    """Override any field of the preset, e.g. ``{step_threshold_deg: 30}``."""

    @pydantic.field_validator("preset")
    @classmethod
    def _known_preset(cls, name: str) -> str:
        preset(name)  # raises ValueError naming the presets
        return name

    @pydantic.field_validator("options")
    @classmethod
    def _options_fit_the_preset(
        cls, options: dict[str, Any], info: pydantic.ValidationInfo
    ) -> dict[str, Any]:
        name = info.data.get("preset")
        if options and name is not None:  # a bad preset has been reported already
            _apply(name, options)
        return options


def options_of(settings: InferenceSettings) -> InferenceOptions:
    """The preset's :class:`~world_model.inference_options.InferenceOptions` with the overrides."""
    return _apply(settings.preset, settings.options)


def _apply(name: str, options: dict[str, Any]) -> InferenceOptions:
    """Raises ValueError as ``key: expected …`` (the caller's path leads up to ``options``)."""
    try:
        given = InferenceOverrides.model_validate(options)
    except pydantic.ValidationError as exc:
        raise ValueError(error_line(exc, "", InferenceOverrides).removeprefix(": ")) from None
    try:
        return dataclasses.replace(preset(name), **given.model_dump(exclude_none=True))
    except ValueError as exc:  # the option set's own range checks
        raise ValueError(str(exc)) from None

"""Documentation generated from the document models, so it cannot drift from the code.

``home-emergency config reference`` prints ``docs/configuration.md`` (every key of the
robot config with its type, default and meaning); ``home-emergency config schemas
--out docs/schemas`` writes the JSON Schemas of the file formats (``file-*.json``).
A test compares both with what is checked in.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import annotated_types
import pydantic
from pydantic.fields import FieldInfo

from perception.triggers import TriggersFile
from robot_app.config import AppConfig
from sim_backend.episode import EpisodeFile
from sim_backend.scene import SceneFile
from world_model.inference_options import preset
from world_model.pdsg import GraphFile
from world_model.settings import InferenceOverrides
from world_model.traits import TraitsFile

# File name in docs/schemas → the model of that file format.
FILE_SCHEMAS: dict[str, type[pydantic.BaseModel]] = {
    "file-robot-config.json": AppConfig,
    "file-scene.json": SceneFile,
    "file-episode.json": EpisodeFile,
    "file-pdsg.json": GraphFile,
    "file-triggers.json": TriggersFile,
    "file-traits.json": TraitsFile,
}


def file_schema(model: type[pydantic.BaseModel], name: str) -> dict[str, Any]:
    schema = model.model_json_schema()
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"https://homeemergency.invalid/schemas/{name}",
        **schema,
    }
    return schema


def write_schemas(out: Path) -> list[Path]:
    """Write every file format's JSON Schema under ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, model in FILE_SCHEMAS.items():
        path = out / name
        path.write_text(json.dumps(file_schema(model, name), indent=2) + "\n", encoding="utf-8")
        paths.append(path)
    return paths


# --- the config reference ----------------------------------------------------------------


def _model_of(tp: Any) -> type[pydantic.BaseModel] | None:
    tp = _strip(tp)
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and len(args) == 1:
        tp = _strip(args[0])
    if isinstance(tp, type) and issubclass(tp, pydantic.BaseModel):
        return tp
    return None


def _strip(tp: Any) -> Any:
    while typing.get_origin(tp) is Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _constraints(metadata: list[Any], extra: Any) -> str:
    lo = hi = ""
    for m in metadata:
        if isinstance(m, annotated_types.Ge):
            lo = f"≥ {m.ge}"
        elif isinstance(m, annotated_types.Gt):
            lo = f"> {m.gt}"
        elif isinstance(m, annotated_types.Le):
            hi = f"≤ {m.le}"
        elif isinstance(m, annotated_types.Lt):
            hi = f"< {m.lt}"
    text = ", ".join(x for x in (lo, hi) if x)
    unit = extra.get("unit") if isinstance(extra, dict) else None
    return f"{text} {unit}".strip() if unit else text


def _type(tp: Any, info: FieldInfo | None = None) -> str:
    """A reader's name for a field type: ``number > 0``, ``one of sim, vlm`` …"""
    metadata = list(info.metadata) if info is not None else []
    extra = info.json_schema_extra if info is not None else None
    while typing.get_origin(tp) is Annotated:
        args = typing.get_args(tp)
        tp = args[0]
        for a in args[1:]:
            if isinstance(a, FieldInfo):
                metadata += a.metadata
                extra = extra or a.json_schema_extra
            else:
                metadata.append(a)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        base = " or ".join(_type(a) for a in inner)
        return f"{base} or null" if len(inner) < len(args) else base
    if origin is Literal:
        return "one of " + ", ".join(f"`{a}`" for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type(args[0])}"
        return "[" + ", ".join(_type(a) for a in args) + "]"
    if origin is list:
        return f"list of {_type(args[0])}"
    if origin is dict:
        return f"mapping of {_type(args[0])} → {_type(args[1])}"
    name = {float: "number", int: "integer", bool: "true/false", str: "text"}.get(tp)
    if name is None:
        return "any" if tp is Any else getattr(tp, "__name__", str(tp))
    limits = _constraints(metadata, extra)
    pattern = next((m.pattern for m in metadata if hasattr(m, "pattern") and m.pattern), None)
    if pattern:
        limits = f"matching `{pattern}`"
    return f"{name} {limits}".strip()


_NOTHING = object()


def _default(info: FieldInfo, value: Any = _NOTHING) -> str:
    if value is _NOTHING:
        if info.is_required():
            return "(required)"
        value = info.get_default(call_default_factory=True)
    if isinstance(value, pydantic.BaseModel):
        return "(section)"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, tuple):
        value = list(value)
    return f"`{json.dumps(value, ensure_ascii=False)}`"


def _own_doc(model: type[Any]) -> str:
    """The class's own docstring (not one inherited from a base)."""
    doc = vars(model).get("__doc__")
    return doc if isinstance(doc, str) else ""


def _doc(text: str | None) -> str:
    return " ".join((text or "").split()).replace("|", "\\|")


def _section(
    model: type[pydantic.BaseModel],
    prefix: str,
    out: list[str],
    defaults: pydantic.BaseModel | None = None,
) -> None:
    """One table per section; ``defaults`` is the section's default value, if it has one."""
    overrides = model is InferenceOverrides
    preset_values = dataclasses.asdict(preset("default")) if overrides else {}
    rows: list[str] = []
    nested: list[tuple[str, type[pydantic.BaseModel], pydantic.BaseModel | None]] = []
    for name, info in model.model_fields.items():
        sub = _model_of(info.annotation)
        key = f"{prefix}.{name}" if prefix else name
        value = getattr(defaults, name) if defaults is not None else _NOTHING
        if sub is not None:
            inner = value if isinstance(value, pydantic.BaseModel) else None
            if inner is None and not info.is_required():
                given = info.get_default(call_default_factory=True)
                inner = given if isinstance(given, pydantic.BaseModel) else None
            nested.append((key, sub, inner))
            continue
        kind = _type(info.annotation, info).replace("|", "\\|")
        default = _default(info, value)
        if overrides:  # unset means "as the preset": show the default preset's value
            kind = kind.removesuffix(" or null")
            default = f"`{json.dumps(preset_values[name])}`"
        rows.append(f"| `{name}` | {kind} | {default} | {_doc(info.description)} |")
        if not overrides and key == "inference.options":
            nested.append((key, InferenceOverrides, None))
    if rows:
        out.append(f"### `{prefix}`\n")
        if overrides:
            out.append(
                "Fields of `world_model.inference_options.InferenceOptions`, each optional; the"
                " default column is the `default` preset (see docs/world_model.md).\n"
            )
        elif _own_doc(model):
            out.append(_doc(_own_doc(model)) + "\n")
        out.append("| key | type | default | meaning |")
        out.append("| --- | --- | --- | --- |")
        out.extend(rows)
        out.append("")
    for key, sub, inner in nested:
        _section(sub, key, out, inner)


def config_reference() -> str:
    """``docs/configuration.md``: every key of the robot config, generated from the models."""
    out = [
        "# Configuration reference",
        "",
        "<!-- Generated by `home-emergency config reference > docs/configuration.md`;",
        "     a test checks it matches the models. Do not edit by hand. -->",
        "",
        "`config/robot.yaml` holds the robot's settings; every section and every key is",
        "optional and the values shipped there are the defaults below. `--config FILE`",
        "reads another file, `--set KEY=VALUE` overrides one key (the value is YAML:",
        "`--set tree.leg_steps=8`, `--set inference.options={step_threshold_deg: 30}`).",
        "An unknown key, a wrong type or a value out of range stops the program at start",
        "with one line naming the file (or `--set`), the path to the key and what was",
        "expected, and exit status 2:",
        "",
        "```",
        "home-emergency: error: robot.yaml: tree.tick_hz: expected > 0, got -1.0",
        "home-emergency: error: --set: perceptoin: unknown key (expected one of: alert, …)",
        "```",
        "",
        'Numbers must be numbers (`"12"` is not 12, `true` is not 1), NaN and infinity are',
        "refused, and so is a robot id that is not one Zenoh key chunk (`a/b`). The JSON",
        "Schema of the whole file is `docs/schemas/file-robot-config.json`.",
        "",
        "## Sections",
        "",
    ]
    for name, info in AppConfig.model_fields.items():
        sub = _model_of(info.annotation)
        about = _doc(info.description) or (_doc(_own_doc(sub)) if sub is not None else "")
        owner = f" (`{sub.__module__}.{sub.__name__}`)" if sub is not None else ""
        out.append(f"- `{name}`{owner}: {about}".rstrip(": "))
    out.append("")
    out.append("## Keys")
    out.append("")
    defaults = AppConfig()
    for name, info in AppConfig.model_fields.items():
        sub = _model_of(info.annotation)
        if sub is not None:
            value = getattr(defaults, name)
            _section(sub, name, out, value if value is not None else sub())
    return "\n".join(out).rstrip() + "\n"

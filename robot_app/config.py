"""Configuration: YAML files under ``config/`` read into typed, validated settings.

Each section of a YAML file maps onto a frozen dataclass by field name and type
annotation. A wrong key, type or range fails at start with a :class:`ConfigError`
naming the file, the key and what was expected — the CLI prints it and exits
non-zero, without a traceback.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, Union

import yaml

from behaviours.settings import TreeSettings
from skills.settings import AlertSettings, NavigationSettings, VerifySettings
from world_model.settings import InferenceSettings

T = TypeVar("T")


class ConfigError(ValueError):
    """A user-facing configuration error: names the file, the key and the expectation."""


def config_dir() -> Path:
    """The shipped ``config/`` folder: next to the packages in a checkout, or under share/."""
    here = Path(__file__).resolve().parent.parent / "config"
    if here.is_dir():
        return here
    installed = Path(sys.prefix) / "share" / "home-emergency" / "config"
    if installed.is_dir():
        return installed
    raise ConfigError(f"cannot find the shipped config folder (looked in {here} and {installed})")


def read_yaml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from exc
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise ConfigError(f"{path}: not valid YAML{where}: {getattr(exc, 'problem', exc)}") from exc
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(doc).__name__}")
    return doc


def build(cls: type[T], doc: Mapping[str, Any] | None, source: str, prefix: str = "") -> T:
    """Build the dataclass ``cls`` from ``doc``; unknown keys and bad values are errors."""
    doc = {} if doc is None else doc
    where = f"{source}: {prefix}" if prefix else f"{source}: "
    if not isinstance(doc, Mapping):
        section = prefix.rstrip(".") or "top level"
        raise ConfigError(f"{source}: {section}: expected a mapping, got {type(doc).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for key in doc:
        if key not in names:
            raise ConfigError(
                f"{where}{key}: unknown key (expected one of: {', '.join(sorted(names))})"
            )
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if f.name in doc:
            kwargs[f.name] = _coerce(hints[f.name], doc[f.name], source, f"{prefix}{f.name}")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{source}: {prefix}{exc}") from exc


def _coerce(tp: Any, value: Any, source: str, key: str) -> Any:
    def fail(expected: str) -> ConfigError:
        return ConfigError(f"{source}: {key}: expected {expected}, got {value!r}")

    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        last: ConfigError | None = None
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(a, value, source, key)
            except ConfigError as exc:
                last = exc
        assert last is not None
        raise last
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise fail("true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail("an integer")
        return value
    if tp is float:
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise fail("a number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise fail("a string")
        return value
    if origin is typing.Literal:
        if value not in args:
            raise fail("one of " + ", ".join(repr(a) for a in args))
        return value
    if origin in (list, tuple):
        if not isinstance(value, list):
            raise fail("a list")
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise fail(f"a list of {len(args)} items")
            return tuple(
                _coerce(a, v, source, f"{key}[{i}]")
                for i, (a, v) in enumerate(zip(args, value, strict=True))
            )
        item = args[0] if args else Any
        items = [_coerce(item, v, source, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise fail("a mapping")
        return {str(k): _coerce(args[1], v, source, f"{key}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return build(tp, value, source, prefix=f"{key}.")
    raise TypeError(f"config type {tp!r} is not supported")  # programming error


# --- the application's own settings -----------------------------------------------------


@dataclass(frozen=True)
class RobotSettings:
    robot_id: str = "robot"
    radius: float = 0.25
    map_resolution: float = 0.05
    state_dir: str = "~/.local/state/home-emergency"
    # Which composition ``home-emergency run`` starts: "robot" (a real base and sensors,
    # no simulator; what the systemd unit runs) or "sim" (the simulator as the backend).
    backend: str = "robot"

    def __post_init__(self) -> None:
        if not 0.05 <= self.radius <= 1.0:
            raise ValueError(f"radius: expected 0.05–1.0 m, got {self.radius}")
        if self.backend not in ("sim", "robot"):
            raise ValueError(f"backend: expected sim or robot, got {self.backend!r}")


@dataclass(frozen=True)
class AppConfig:
    robot: RobotSettings = field(default_factory=RobotSettings)
    tree: TreeSettings = field(default_factory=TreeSettings)
    inference: InferenceSettings = field(default_factory=InferenceSettings)
    navigation: NavigationSettings = field(default_factory=NavigationSettings)
    verify: VerifySettings = field(default_factory=VerifySettings)
    alert: AlertSettings = field(default_factory=AlertSettings)
    sections: dict[str, Any] = field(default_factory=dict)


def state_dir(cfg: AppConfig, override: str | Path | None = None) -> Path:
    """Where the robot keeps what it learns: ``override``, else systemd's
    ``$STATE_DIRECTORY`` (the unit's ``StateDirectory=``), else ``robot.state_dir``."""
    if override is not None:
        return Path(override).expanduser()
    env = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
    return Path(env or cfg.robot.state_dir).expanduser()


_SECTIONS: dict[str, type[Any]] = {
    "robot": RobotSettings,
    "tree": TreeSettings,
    "inference": InferenceSettings,
    "navigation": NavigationSettings,
    "verify": VerifySettings,
    "alert": AlertSettings,
}


def load_config(
    path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> AppConfig:
    """Read the app config (default ``config/robot.yaml``) with dotted-key overrides.

    Sections not owned by the app itself (``sim``, ``perception``, ``triggers`` …)
    are kept raw in ``sections`` for their components to build.
    """
    path = Path(path) if path is not None else config_dir() / "robot.yaml"
    doc = read_yaml(path)
    for dotted, value in (overrides or {}).items():
        node = doc
        parts = dotted.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {dotted}: {p} is not a section")
        node[parts[-1]] = value
    built: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    for key, value in doc.items():
        if key in _SECTIONS:
            built[key] = build(_SECTIONS[key], value, str(path), prefix=f"{key}.")
        else:
            extra[key] = value
    return AppConfig(**built, sections=extra)

"""Configuration: ``config/robot.yaml`` read into one typed, validated document.

Every section is a pydantic model that lives with its component (the tree's in
``behaviours.settings``, the skills' in ``skills.settings`` …) and forbids unknown
keys, so a misspelt key fails like a wrong value: at start, with one
:class:`ConfigError` line naming the file, the path to the key and what was
expected. ``--set KEY=VALUE`` overrides go through the same validation. The CLI
prints the line and exits with status 2, without a traceback.

``home-emergency config reference`` prints every key, type and default (the
reference in ``docs/configuration.md`` is that output).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import Field

from behaviours.settings import TreeSettings
from interfaces.documents import MiB, parse_yaml, read_text
from interfaces.validation import Document, DocumentError, StrictFloat, StrictStr, validate
from perception.camera import CameraSettings
from perception.classifier import ClassifierSettings
from perception.listen import DirectionSettings
from perception.microphone import MicrophoneSettings
from perception.triggers import TriggerSettings, TriggersFile
from perception.vlm import VlmSettings
from robot_app.integrations import IntegrationsSettings
from skills.explore import ExploreSettings
from skills.path_follower import FollowerSettings
from skills.settings import AlertSettings, NavigationSettings, VerifySettings
from world_model.routine import RoutineSettings
from world_model.settings import InferenceSettings

MAX_CONFIG_BYTES = 1 * MiB
# A robot id is one chunk of every Zenoh key expression: no '/', wildcards or '$'.
ROBOT_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"


class ConfigError(DocumentError):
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
    """A YAML file whose top level is a mapping (an empty file is an empty mapping)."""
    try:
        doc = parse_yaml(read_text(path, MAX_CONFIG_BYTES, "config file"), str(path))
    except DocumentError as exc:
        raise ConfigError(str(exc)) from None
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(doc).__name__}")
    return doc


# --- the application's own settings -----------------------------------------------------


class RobotSettings(Document):
    robot_id: StrictStr = Field(default="robot", pattern=ROBOT_ID_PATTERN)
    """Names the robot in every Zenoh key (``homeemergency/<robot_id>/…``)."""
    radius: StrictFloat = Field(default=0.25, ge=0.05, le=1.0, json_schema_extra={"unit": "m"})
    """The disc the planner keeps clear."""
    map_resolution: StrictFloat = Field(
        default=0.05, ge=0.01, le=0.5, json_schema_extra={"unit": "m"}
    )
    """Metres per cell of the occupancy and room maps."""
    state_dir: StrictStr = Field(
        default="~/.local/state/home-emergency", min_length=1, max_length=4096
    )
    """Map, P-DSG, routine history, alert outbox (``$STATE_DIRECTORY`` wins when set)."""
    backend: Literal["robot", "sim"] = "robot"
    """Which composition ``home-emergency run`` starts: robot (a real base and sensors, no
    simulator; what the systemd unit runs) or sim (the simulator as the backend)."""


class PerceptionSettings(Document):
    classifier: ClassifierSettings = ClassifierSettings()
    """The sound-event classifier."""
    direction: DirectionSettings = DirectionSettings()
    """The direction-of-arrival estimate."""


class AppConfig(Document):
    """The robot config (``config/robot.yaml``): every section optional, every key too."""

    robot: RobotSettings = RobotSettings()
    tree: TreeSettings = TreeSettings()
    inference: InferenceSettings = InferenceSettings()
    navigation: NavigationSettings = NavigationSettings()
    verify: VerifySettings = VerifySettings()
    vlm: VlmSettings = VlmSettings()
    """The vision-language model endpoint (``verify.backend: vlm``)."""
    alert: AlertSettings = AlertSettings()
    perception: PerceptionSettings = PerceptionSettings()
    triggers: TriggerSettings | None = None
    """Which sound labels start a search; absent: the shipped ``config/triggers.yaml``."""
    explore: ExploreSettings = ExploreSettings()
    """Exploration (``home-emergency explore``)."""
    routine: RoutineSettings = RoutineSettings()
    microphone: MicrophoneSettings = MicrophoneSettings()
    """The robot's microphone (the robot composition)."""
    camera: CameraSettings = CameraSettings()
    """The robot's camera (the robot composition)."""
    follower: FollowerSettings = FollowerSettings()
    """Pure pursuit along the planned path (a continuous base, the robot composition)."""
    """The person's learned routine (``home-emergency routine``)."""
    integrations: IntegrationsSettings = IntegrationsSettings()
    """Alerts to MQTT (Home Assistant) and a webhook, from the alert outbox."""


def state_dir(cfg: AppConfig, override: str | Path | None = None) -> Path:
    """Where the robot keeps what it learns: ``override``, else systemd's
    ``$STATE_DIRECTORY`` (the unit's ``StateDirectory=``), else ``robot.state_dir``."""
    if override is not None:
        return Path(override).expanduser()
    env = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
    return Path(env or cfg.robot.state_dir).expanduser()


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``["tree.leg_steps=8"]`` → ``{"tree.leg_steps": 8}``; values are YAML."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set {item[:60]!r}: expected KEY=VALUE, e.g. tree.leg_steps=8")
        key, value = item.split("=", 1)
        if not key or any(not p for p in key.split(".")):
            raise ConfigError(f"--set {item[:60]!r}: expected a dotted key, e.g. tree.leg_steps")
        try:
            out[key] = parse_yaml(value, f"--set {key[:60]}")
        except DocumentError as exc:
            raise ConfigError(str(exc)) from None
    return out


def load_config(
    path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> AppConfig:
    """Read the app config (default ``config/robot.yaml``) with dotted-key overrides.

    A bad file names the file; once the file is good, a bad override names ``--set``.
    """
    path = Path(path) if path is not None else config_dir() / "robot.yaml"
    doc = read_yaml(path)
    cfg = _validate(doc, str(path))
    if not overrides:
        return cfg
    for dotted, value in overrides.items():
        node = doc
        parts = dotted.split(".")
        for i, p in enumerate(parts[:-1]):
            child = node.setdefault(p, {})
            if child is None:  # an empty YAML section
                child = node[p] = {}
            if not isinstance(child, dict):
                where = ".".join(parts[: i + 1])
                raise ConfigError(f"--set {dotted[:60]}: {where[:60]} is not a section")
            node = child
        node[parts[-1]] = value
    return _validate(doc, "--set")


def _validate(doc: Mapping[str, Any], source: str) -> AppConfig:
    try:
        return validate(AppConfig, doc, source)
    except DocumentError as exc:
        raise ConfigError(str(exc)) from None


def triggers_of(cfg: AppConfig) -> TriggerSettings:
    """The ``triggers`` section of the robot config, else the shipped ``config/triggers.yaml``."""
    if cfg.triggers is not None:
        return cfg.triggers
    path = config_dir() / "triggers.yaml"
    try:
        return validate(TriggersFile, read_yaml(path), str(path)).triggers
    except DocumentError as exc:
        raise ConfigError(str(exc)) from None

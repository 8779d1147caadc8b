"""Every Zenoh payload, defined once, versioned, and validated on receipt.

Structured payloads are JSON objects with a ``schema`` field such as
``"audio_event/1"``: a plain Zenoh client decodes them with ``json.loads``.
Audio is raw little-endian PCM in the payload with an :class:`AudioFrameHeader`
as JSON in the attachment; camera images are JPEG with an :class:`ImageHeader`
attachment.

:func:`decode` checks every field's type against the dataclass annotations and
raises :class:`SchemaError` naming the field; receivers log and drop such
messages (see :func:`interfaces.session.safe_handler`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import secrets
import types
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar, Union

import numpy as np
from numpy.typing import NDArray

T = TypeVar("T", bound="Message")


class SchemaError(ValueError):
    """A payload does not match its schema; the message names the field."""


@dataclass
class Message:
    SCHEMA: ClassVar[str] = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict; nested messages keep their own ``schema`` field."""
        out: dict[str, Any] = {"schema": self.SCHEMA}
        for name, _, _ in _fields(type(self)):
            out[name] = _jsonable(getattr(self, name))
        return out

    def encode(self) -> bytes:
        return json.dumps(self.to_dict(), allow_nan=False, separators=(",", ":")).encode()


def _jsonable(value: Any) -> Any:
    if isinstance(value, Message):
        return value.to_dict()
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return value


_REGISTRY: dict[str, type[Message]] = {}


def message(cls: type[T]) -> type[T]:
    """Register a message class under its ``SCHEMA``."""
    if not cls.SCHEMA or cls.SCHEMA in _REGISTRY:
        raise RuntimeError(f"bad or duplicate schema {cls.SCHEMA!r}")
    _REGISTRY[cls.SCHEMA] = cls
    return cls


def decode(cls: type[T], payload: bytes | str | dict[str, Any]) -> T:
    """Parse and validate ``payload`` as ``cls``; raise :class:`SchemaError` on any mismatch."""
    if isinstance(payload, dict):
        doc: Any = payload
    else:
        try:
            doc = json.loads(payload)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise SchemaError(f"{cls.SCHEMA}: payload is not JSON ({exc})") from exc
    if not isinstance(doc, dict):
        raise SchemaError(f"{cls.SCHEMA}: expected a JSON object, got {type(doc).__name__}")
    return _build(cls, doc, cls.SCHEMA)


_FIELDS: dict[type[Message], list[tuple[str, Any, bool]]] = {}


def _fields(cls: type[Message]) -> list[tuple[str, Any, bool]]:
    """(name, resolved type, required) per field, resolved once per class (the costly part)."""
    if cls not in _FIELDS:
        hints = typing.get_type_hints(cls)
        _FIELDS[cls] = [
            (
                f.name,
                hints[f.name],
                f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING,
            )
            for f in dataclasses.fields(cls)
        ]
    return _FIELDS[cls]


def _build(cls: type[T], doc: dict[str, Any], where: str) -> T:
    schema = doc.get("schema")
    if cls.SCHEMA and schema != cls.SCHEMA:
        name, _, version = cls.SCHEMA.partition("/")
        if isinstance(schema, str) and schema.startswith(name + "/"):
            raise SchemaError(
                f"{where}: schema version {schema!r} is not supported (expected {version})"
            )
        raise SchemaError(f"{where}: expected schema {cls.SCHEMA!r}, got {schema!r}")
    kwargs: dict[str, Any] = {}
    for name, tp, required in _fields(cls):
        if name in doc:
            kwargs[name] = _check(tp, doc[name], f"{where}.{name}")
        elif required:
            raise SchemaError(f"{where}.{name}: missing")
    return cls(**kwargs)


def _check(tp: Any, value: Any, where: str) -> Any:
    # Scalars first: they are most fields, and need no typing introspection.
    if tp is bool:
        if not isinstance(value, bool):
            raise SchemaError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SchemaError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise SchemaError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise SchemaError(f"{where}: expected a string, got {value!r}")
        return value
    if tp is type(None):
        if value is not None:
            raise SchemaError(f"{where}: expected null")
        return None
    if tp is Any:
        return value
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (Union, types.UnionType):
        for a in args:
            try:
                return _check(a, value, where)
            except SchemaError:
                pass
        raise SchemaError(f"{where}: {value!r} matches none of {tp}")
    if origin is typing.Literal:
        if value not in args:
            raise SchemaError(f"{where}: expected one of {list(args)}, got {value!r}")
        return value
    if origin is list:
        if not isinstance(value, list):
            raise SchemaError(f"{where}: expected a list, got {type(value).__name__}")
        return [_check(args[0], v, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is tuple:
        if not isinstance(value, list):
            raise SchemaError(f"{where}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise SchemaError(f"{where}: expected {len(args)} items, got {len(value)}")
        return tuple(
            _check(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is dict:
        if not isinstance(value, dict):
            raise SchemaError(f"{where}: expected an object, got {type(value).__name__}")
        return {str(k): _check(args[1], v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(tp, type) and issubclass(tp, Message):
        if not isinstance(value, dict):
            raise SchemaError(f"{where}: expected an object")
        return _build(tp, value, where)
    raise TypeError(f"schema type {tp!r} is not supported")  # programming error, not input


# --- sensors and backend ---------------------------------------------------------


@message
@dataclass
class Pose(Message):
    SCHEMA: ClassVar[str] = "pose/1"
    x: float
    y: float
    yaw: float
    t: float = 0.0
    step: int = 0


@message
@dataclass
class AudioFrameHeader(Message):
    """Attachment of an audio frame; the payload is interleaved little-endian PCM."""

    SCHEMA: ClassVar[str] = "audio_frame/1"
    rate: int
    channels: int
    dtype: typing.Literal["float32", "int16"]
    t_start: float
    seq: int
    source: str
    # The sim's pseudo-truth direction (world frame, radians). Privileged: a
    # real microphone never sets it, and only the sim direction estimator reads it.
    privileged_direction: float | None = None
    robot_pose: Pose | None = None
    # Random per start of the publisher: a restarted one (seq from 0 again) is noticed.
    epoch: str = ""


def new_epoch() -> str:
    """A fresh epoch for a publisher's sequence numbers (random, so restarts differ)."""
    return secrets.token_hex(4)


def encode_audio(
    samples: NDArray[np.floating[Any]], header: AudioFrameHeader
) -> tuple[bytes, bytes]:
    """(payload, attachment) for an audio frame of shape (frames, channels)."""
    arr = np.asarray(samples)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.shape[1] != header.channels:
        raise ValueError(f"audio has {arr.shape[1]} channels, header says {header.channels}")
    if header.dtype == "int16":
        pcm = np.clip(np.round(arr * 32767.0), -32768, 32767).astype("<i2")
    else:
        pcm = arr.astype("<f4")
    return pcm.tobytes(), header.encode()


def decode_audio(
    payload: bytes, attachment: bytes | None
) -> tuple[NDArray[np.float32], AudioFrameHeader]:
    """Samples as float32 in [-1, 1], shape (frames, channels), and the header."""
    if attachment is None:
        raise SchemaError("audio_frame/1: missing attachment header")
    header = decode(AudioFrameHeader, attachment)
    if header.rate < 1000 or header.rate > 192000:
        raise SchemaError(f"audio_frame/1.rate: {header.rate} Hz is outside 1000–192000")
    if not 1 <= header.channels <= 64:
        raise SchemaError(f"audio_frame/1.channels: {header.channels} is outside 1–64")
    width = 2 if header.dtype == "int16" else 4
    if len(payload) % (width * header.channels):
        raise SchemaError(
            f"audio_frame/1: payload of {len(payload)} bytes is not whole frames of "
            f"{header.channels} × {header.dtype}"
        )
    if header.dtype == "int16":
        arr = np.frombuffer(payload, dtype="<i2").astype(np.float32) / 32768.0
    else:
        arr = np.frombuffer(payload, dtype="<f4").astype(np.float32)
    return arr.reshape(-1, header.channels), header


@message
@dataclass
class ImageHeader(Message):
    """Attachment of a camera image; the payload is a JPEG."""

    SCHEMA: ClassVar[str] = "image/1"
    width: int
    height: int
    t: float
    seq: int
    hfov_deg: float
    pose: Pose | None = None


@message
@dataclass
class StepRequest(Message):
    SCHEMA: ClassVar[str] = "step_request/1"
    action: typing.Literal["turn_left", "turn_right", "forward", "listen"]


@message
@dataclass
class StepReply(Message):
    SCHEMA: ClassVar[str] = "step_reply/1"
    pose: Pose
    collided: bool
    steps_used: int
    budget: int
    # "" on success, else a code: "BUDGET_EXHAUSTED", "EPISODE_OVER", "BAD_ACTION"
    error: str = ""


@message
@dataclass
class BackendInfo(Message):
    """What the robot is given: its body, its actions, and the maps (base64 raw arrays)."""

    SCHEMA: ClassVar[str] = "backend_info/1"
    kind: str
    robot_radius: float
    turn_deg: float
    forward_m: float
    hfov_deg: float
    step_budget: int
    map_origin: tuple[float, float]
    map_resolution: float
    map_shape: tuple[int, int]
    occupancy_b64: str
    room_index_b64: str
    room_ids: list[str]
    room_types: list[str]
    heatmap: dict[str, float] = field(default_factory=dict)
    hour: float = 12.0
    episode_id: str = ""


# --- skills ----------------------------------------------------------------------


class ErrorCode:
    """Typed result codes every skill uses; recoveries in the tree branch on these."""

    OK = "OK"
    REJECTED = "REJECTED"
    INVALID_GOAL = "INVALID_GOAL"
    TIMEOUT = "TIMEOUT"
    CANCELLED = "CANCELLED"
    SERVER_DIED = "SERVER_DIED"
    SERVER_UNAVAILABLE = "SERVER_UNAVAILABLE"
    PLAN_FAILED = "PLAN_FAILED"
    BLOCKED = "BLOCKED"
    COLLISION = "COLLISION"
    BUDGET_EXHAUSTED = "BUDGET_EXHAUSTED"
    BACKEND_ERROR = "BACKEND_ERROR"
    VERIFY_UNAVAILABLE = "VERIFY_UNAVAILABLE"
    DELIVERY_FAILED = "DELIVERY_FAILED"
    INTERNAL = "INTERNAL"


@message
@dataclass
class SkillGoal(Message):
    SCHEMA: ClassVar[str] = "skill_goal/1"
    goal_id: str
    skill: str
    deadline: float
    params: dict[str, Any] = field(default_factory=dict)


@message
@dataclass
class SkillAck(Message):
    SCHEMA: ClassVar[str] = "skill_ack/1"
    goal_id: str
    accepted: bool
    code: str = ErrorCode.OK
    message: str = ""


@message
@dataclass
class SkillFeedback(Message):
    SCHEMA: ClassVar[str] = "skill_feedback/1"
    goal_id: str
    data: dict[str, Any] = field(default_factory=dict)


@message
@dataclass
class SkillResult(Message):
    SCHEMA: ClassVar[str] = "skill_result/1"
    goal_id: str
    status: typing.Literal["succeeded", "failed", "cancelled"]
    code: str = ErrorCode.OK
    message: str = ""
    data: dict[str, Any] = field(default_factory=dict)


@message
@dataclass
class SkillCancel(Message):
    SCHEMA: ClassVar[str] = "skill_cancel/1"
    goal_id: str


# --- perception, world, alerts ------------------------------------------------------


@message
@dataclass
class AudioEvent(Message):
    """A classified window that matched a trigger list."""

    SCHEMA: ClassVar[str] = "audio_event/1"
    label: str
    score: float
    emergency_class: str
    t: float
    window_start: float
    direction: float | None = None  # world frame, radians
    direction_sigma: float | None = None  # radians; None when unknown
    robot_pose: Pose | None = None
    labels: list[tuple[str, float]] = field(default_factory=list)
    seq: int = 0
    # Per start of perception and of the audio source: (epoch, seq) names an event.
    epoch: str = ""


@message
@dataclass
class WorldRequest(Message):
    """A query to the world model service."""

    SCHEMA: ClassVar[str] = "world_request/1"
    op: typing.Literal["posterior", "observe", "reset", "graph", "paths"]
    observation: Observation | None = None
    robot: tuple[float, float] | None = None
    # reset: the incident's trigger (epoch, seq); sounds heard before it are forgotten.
    audio_seq: int | None = None
    audio_epoch: str = ""


@message
@dataclass
class Observation(Message):
    SCHEMA: ClassVar[str] = "world_observation/1"
    kind: typing.Literal["room_checked", "person_seen", "room_unreachable"]
    room: str
    t: float
    coverage: float = 1.0
    position: tuple[float, float] | None = None


@message
@dataclass
class Posterior(Message):
    SCHEMA: ClassVar[str] = "world_posterior/1"
    rooms: dict[str, float]
    checked: list[str]
    unreachable: list[str]
    best: str | None
    t: float
    grounding: str = ""
    mode: str = ""
    # Where to go to search ``best``: its viewpoint place.
    target: tuple[float, float] | None = None


@message
@dataclass
class SimVerdict(Message):
    """The simulator's stand-in for a VLM verdict (privileged: it reads the scene)."""

    SCHEMA: ClassVar[str] = "sim_verdict/1"
    emergency: bool
    emergency_class: str
    confidence: float
    reasoning: str


@message
@dataclass
class Alert(Message):
    SCHEMA: ClassVar[str] = "alert/1"
    alert_id: str
    robot_id: str
    emergency_class: str
    room: str
    position: tuple[float, float]
    confidence: float
    reasoning: str
    t: float
    image_jpeg_b64: str = ""
    trigger_label: str = ""
    # "could_not_verify": the robot heard trouble but could not verify it (VLM down,
    # timing out, answering nonsense); the image is its best view, for a person to look at.
    kind: typing.Literal["emergency", "could_not_verify"] = "emergency"


@message
@dataclass
class AlertAck(Message):
    SCHEMA: ClassVar[str] = "alert_ack/1"
    alert_id: str
    by: str = ""


@message
@dataclass
class Outcome(Message):
    SCHEMA: ClassVar[str] = "outcome/1"
    outcome: typing.Literal["alert", "all_clear", "budget_exhausted", "failed"]
    rooms_checked: list[str]
    steps: int
    t: float
    alert_room: str | None = None
    emergency_class: str = ""
    message: str = ""


@message
@dataclass
class Health(Message):
    SCHEMA: ClassVar[str] = "health/1"
    component: str
    state: typing.Literal["ok", "degraded", "deaf", "dead"]
    t: float
    message: str = ""
    counters: dict[str, int] = field(default_factory=dict)


@message
@dataclass
class TreeSnapshot(Message):
    SCHEMA: ClassVar[str] = "tree_snapshot/1"
    tick: int
    t: float
    ascii: str
    statuses: dict[str, str] = field(default_factory=dict)


@message
@dataclass
class SemanticFrame(Message):
    """The simulator's ground-truth semantic view with depth (privileged: on a real
    robot an object detector on the RGB-D camera provides the same observations).

    ``semantic_b64`` holds little-endian int16 ids and ``depth_b64`` little-endian
    float32 z-depth in metres (0 = no return), both row-major ``height × width``.
    ``labels``/``categories`` map a semantic id (as text) to an object's id and
    category, for objects only: every other id is background (floor, wall, nothing).
    """

    SCHEMA: ClassVar[str] = "semantic_frame/1"
    width: int
    height: int
    hfov_deg: float
    pitch_deg: float
    eye_height: float
    max_range: float
    pose: Pose
    semantic_b64: str
    depth_b64: str
    labels: dict[str, str] = field(default_factory=dict)
    categories: dict[str, str] = field(default_factory=dict)

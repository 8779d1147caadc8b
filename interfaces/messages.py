"""Every Zenoh payload, defined once, versioned, and validated on receipt.

Structured payloads are JSON objects with a ``schema`` field such as
``"audio_event/1"``: a plain Zenoh client decodes them with ``json.loads``
(JSON Schemas of all of them are in ``docs/schemas/``). Audio is raw
little-endian PCM in the payload with an :class:`AudioFrameHeader` as JSON in
the attachment; camera images are JPEG with an :class:`ImageHeader` attachment.

Every message is a pydantic model (unknown keys rejected, types strict, NaN and
infinity rejected, numbers, strings and lists bounded). :func:`encode` and
:func:`decode` are the one place payloads are turned into bytes and back:
:func:`decode` checks the payload's size before parsing it and raises
:class:`SchemaError` with one line naming the field; receivers log and drop such
messages (see :func:`interfaces.session.safe_handler`), queryables answer them
with an error reply (:func:`interfaces.session.declare_queryable`).

Skills share one action shape (see :mod:`interfaces.action`): a
:class:`SkillGoal` carries the skill's typed goal (e.g. :class:`NavigateGoal`)
in ``params``, a :class:`SkillResult` its typed result in ``data``;
:data:`SKILLS` names the goal, result and feedback type of every skill.
"""

from __future__ import annotations

import hmac
import json
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Annotated, Any, ClassVar, Generic, Literal, TypeVar

import numpy as np
import pydantic
from numpy.typing import NDArray
from pydantic import Field, JsonValue, ValidationInfo, field_validator, model_validator
from pydantic_core import PydanticCustomError

from interfaces.validation import Document, DocumentError, excerpt

M = TypeVar("M", bound="Message")


class SchemaError(DocumentError):
    """A payload does not match its schema; the message is one line naming the field."""


# --- bounded field types ----------------------------------------------------------------
# JSON numbers a JavaScript client reads exactly; every string and list has a ceiling, so
# a message that decodes is also a message of bounded size.

MAX_INT = 2**53
Int = Annotated[int, Field(ge=-MAX_INT, le=MAX_INT)]
Count = Annotated[int, Field(ge=0, le=MAX_INT)]
# Goal and alert ids: short and plain, so they are safe to echo and to log.
Id = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:\-]+$")]
GoalId = Annotated[str, Field(max_length=64, pattern=r"^[A-Za-z0-9_.:\-]*$")]
Name = Annotated[str, Field(max_length=256)]  # room ids, labels, component names
Text = Annotated[str, Field(max_length=4096)]  # messages, reasoning
Blob = Annotated[str, Field(max_length=24 * 2**20)]  # base64 arrays and images
Point = tuple[float, float]
Unit = Annotated[float, Field(ge=0.0, le=1.0)]
MAX_ITEMS = 10_000


def version(tag: str) -> Any:
    """The ``schema`` field of a message: its name and version, e.g. ``pose/1``."""
    return Field(tag, alias="schema")


def _require_schema(schema: dict[str, Any]) -> None:
    # The field has a default for senders in Python; on the wire it is required.
    required = schema.setdefault("required", [])
    if "schema" in schema.get("properties", {}) and "schema" not in required:
        required.insert(0, "schema")


WIRE = {"wire": True}


class Message(Document):
    """Base of every payload: a ``schema_`` literal (``schema`` on the wire) per class."""

    model_config = pydantic.ConfigDict(
        strict=True, serialize_by_alias=True, json_schema_extra=_require_schema
    )

    SCHEMA: ClassVar[str] = ""
    # The largest encoded payload :func:`decode` parses (checked before parsing).
    MAX_BYTES: ClassVar[int] = 64 * 1024

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        field = cls.model_fields.get("schema_")
        if field is not None:
            cls.SCHEMA = str(field.default)
        # A generic envelope (SkillGoal[NavigateGoal]) may carry as much as its content.
        for arg in cls.__pydantic_generic_metadata__["args"]:
            if isinstance(arg, type) and issubclass(arg, Message):
                cls.MAX_BYTES = max(cls.MAX_BYTES, arg.MAX_BYTES + 4096)

    @model_validator(mode="after")
    def _schema_on_the_wire(self, info: ValidationInfo) -> Message:
        if info.context is WIRE and "schema_" not in self.model_fields_set:
            raise PydanticCustomError(
                "schema_missing",
                "the 'schema' key is missing (expected {expected})",
                {"expected": repr(self.SCHEMA)},
            )
        return self

    def encode(self) -> bytes:
        return encode(self)

    def to_dict(self) -> dict[str, Any]:
        """The JSON document as Python values (nested messages keep their ``schema``)."""
        out: dict[str, Any] = self.model_dump(mode="json", by_alias=True)
        return out


def encode(msg: Message) -> bytes:
    """The payload of ``msg``: compact JSON."""
    return msg.__pydantic_serializer__.to_json(msg, by_alias=True)


def decode(cls: type[M], payload: bytes | bytearray | str | Mapping[str, Any]) -> M:
    """Parse and validate ``payload`` as ``cls``; :class:`SchemaError` on any mismatch.

    Bounded before and while parsing: a payload over ``cls.MAX_BYTES`` is refused
    unread, the parser stops at a nesting depth of a few hundred and at numbers of
    more than ~4300 digits, and every field has a type with limits (integers within
    ±2⁵³, finite floats, capped strings and lists).
    """
    if isinstance(payload, Mapping):
        payload = json.dumps(payload, allow_nan=False)
    size = len(payload)
    if size > cls.MAX_BYTES:
        raise SchemaError(
            f"{cls.SCHEMA}: payload of {size} bytes is over the limit of {cls.MAX_BYTES}"
        )
    try:
        return cls.model_validate_json(payload, context=WIRE)
    except pydantic.ValidationError as exc:
        raise SchemaError(wire_error(exc, cls.SCHEMA)) from None


def wire_error(exc: pydantic.ValidationError, source: str) -> str:
    """One line for the first error of ``exc``: ``source: path: what (got excerpt)``."""
    errors = exc.errors(include_url=False)
    err = errors[0]
    loc = ".".join(str(p) for p in err["loc"])
    kind = err["type"]
    more = f" [+{len(errors) - 1} more]" if len(errors) > 1 else ""
    if kind == "json_invalid":
        return f"{source}: payload is not JSON ({err['msg'].removeprefix('Invalid JSON: ')})"
    if kind in ("model_type", "model_attributes_type", "dict_type") and not loc:
        return f"{source}: expected a JSON object, got {excerpt(err['input'])}"
    if kind == "literal_error" and loc.endswith("schema"):
        got, expected = err["input"], str(err["ctx"]["expected"]).strip("'")
        name, _, version = expected.partition("/")
        if isinstance(got, str) and got.startswith(name + "/"):
            return (
                f"{source}: {loc}: schema version {excerpt(got)} is not supported "
                f"(expected {version})"
            )
        return f"{source}: {loc}: expected schema {expected!r}, got {excerpt(got)}"
    msg = {"extra_forbidden": "unknown key", "missing": "required key missing"}.get(
        kind, err["msg"]
    )
    got = "" if kind == "missing" else f" (got {excerpt(err['input'])})"
    return f"{source}: {loc or '(top level)'}: {msg}{got}{more}"


# --- vocabularies -------------------------------------------------------------------------


class ErrorCode(StrEnum):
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
    EPISODE_OVER = "EPISODE_OVER"
    BAD_ACTION = "BAD_ACTION"
    BACKEND_ERROR = "BACKEND_ERROR"
    VERIFY_UNAVAILABLE = "VERIFY_UNAVAILABLE"
    DELIVERY_FAILED = "DELIVERY_FAILED"
    INTERNAL = "INTERNAL"


class EmergencyClass(StrEnum):
    """What kind of emergency: one vocabulary for sounds, episodes, verdicts and alerts."""

    FALL = "fall"
    FIRE = "fire"
    DISTRESS = "distress"  # a call for help or a scream
    OTHER = "other"  # the verifier saw something wrong that is neither

    @classmethod
    def parse(cls, text: str) -> EmergencyClass:
        """A class from a file, accepting the plural names older files use (``falls``)."""
        name = _LEGACY_CLASSES.get(text, text)
        try:
            return cls(name)
        except ValueError:
            raise ValueError(
                f"unknown emergency class {excerpt(text)}; expected one of "
                + ", ".join(c.value for c in cls)
            ) from None


_LEGACY_CLASSES = {"falls": "fall", "fires": "fire"}


class VerifyOutcome(StrEnum):
    """A verifier's answer; one that cannot answer is ``unverified``, never a "no"."""

    EMERGENCY = "emergency"
    NO_EMERGENCY = "no_emergency"
    UNVERIFIED = "unverified"


# --- sensors and backend ------------------------------------------------------------------


class Pose(Message):
    """Where the robot is: map frame, metres and radians; ``step``: actions taken so far."""

    schema_: Literal["pose/1"] = version("pose/1")
    x: float
    y: float
    yaw: float
    t: float = 0.0
    step: Count = 0


# --- the base driver contract (interfaces/base_driver.py) ---------------------------------

Speed = Annotated[float, Field(ge=-100.0, le=100.0)]  # m/s or rad/s: far beyond any base


class BaseInfo(Message):
    """A base driver's limits (``base/info``)."""

    schema_: Literal["base_info/1"] = version("base_info/1")
    kind: Name  # "sim", or the driver's name
    robot_radius: Annotated[float, Field(gt=0.0, le=10.0)]
    max_linear: Annotated[float, Field(gt=0.0, le=100.0)]  # m/s
    max_angular: Annotated[float, Field(gt=0.0, le=100.0)]  # rad/s
    deadman_s: Annotated[float, Field(gt=0.0, le=60.0)]  # stops when no command came this long
    odom_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 20.0


class VelocityCommand(Message):
    """Speeds for the base (``base/cmd_vel``); the driver clips them to its limits."""

    schema_: Literal["base_cmd_vel/1"] = version("base_cmd_vel/1")
    linear: Speed  # m/s, forward positive
    angular: Speed  # rad/s, counter-clockwise positive
    t: float = 0.0
    seq: Count = 0


class Odometry(Message):
    """The base's pose in the map frame and its speeds (``base/odom``)."""

    schema_: Literal["base_odom/1"] = version("base_odom/1")
    x: float
    y: float
    yaw: float
    linear: float = 0.0
    angular: float = 0.0
    t: float = 0.0
    seq: Count = 0


class BaseSafety(Message):
    """Bumper and cliff (``base/safety``): while either is set the base will not drive forward."""

    schema_: Literal["base_safety/1"] = version("base_safety/1")
    bumper: bool
    cliff: bool
    t: float = 0.0
    message: Text = ""


AudioDtype = Literal["float32", "int16"]
MAX_AUDIO_BYTES = 8 * 2**20  # one frame's PCM: 4 s of 16 channels at 32 kHz in float32


class AudioFrameHeader(Message):
    """Attachment of an audio frame; the payload is interleaved little-endian PCM."""

    schema_: Literal["audio_frame/1"] = version("audio_frame/1")
    MAX_BYTES: ClassVar[int] = 4096
    rate: Annotated[int, Field(ge=1000, le=192_000)]
    channels: Annotated[int, Field(ge=1, le=64)]
    dtype: AudioDtype
    t_start: float
    seq: Count
    source: Name
    # The sim's pseudo-truth direction (world frame, radians). Privileged: a
    # real microphone never sets it, and only the sim direction estimator reads it.
    privileged_direction: float | None = None
    robot_pose: Pose | None = None
    # Random per start of the publisher: a restarted one (seq from 0 again) is noticed.
    epoch: Annotated[str, Field(max_length=64)] = ""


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
    """Samples as float32 in [-1, 1], shape (frames, channels), and the header.

    Refuses frames over :data:`MAX_AUDIO_BYTES` and samples that are NaN or infinite.
    """
    if attachment is None:
        raise SchemaError("audio_frame/1: missing attachment header")
    header = decode(AudioFrameHeader, attachment)
    if len(payload) > MAX_AUDIO_BYTES:
        raise SchemaError(
            f"audio_frame/1: payload of {len(payload)} bytes is over the limit of {MAX_AUDIO_BYTES}"
        )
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
        if not np.all(np.isfinite(arr)):
            raise SchemaError("audio_frame/1: payload contains NaN or infinite samples")
    return arr.reshape(-1, header.channels), header


class ImageHeader(Message):
    """Attachment of a camera image; the payload is a JPEG."""

    schema_: Literal["image/1"] = version("image/1")
    MAX_BYTES: ClassVar[int] = 4096
    width: Annotated[int, Field(ge=1, le=16384)]
    height: Annotated[int, Field(ge=1, le=16384)]
    t: float
    seq: Count
    hfov_deg: float
    pose: Pose | None = None


Action = Literal["turn_left", "turn_right", "forward", "listen"]


class StepRequest(Message):
    """One discrete action of the robot (a query on ``backend/step``)."""

    schema_: Literal["step_request/1"] = version("step_request/1")
    action: Action


class StepReply(Message):
    """What one action did: the new pose, whether a move was refused by an obstacle."""

    schema_: Literal["step_reply/1"] = version("step_reply/1")
    pose: Pose
    collided: bool
    steps_used: Count
    budget: Count
    # None on success, else why the step was refused (BUDGET_EXHAUSTED, EPISODE_OVER,
    # BAD_ACTION).
    error: ErrorCode | None = None


class BackendInfo(Message):
    """What the robot is given: its body, its actions, and the maps (base64 raw arrays)."""

    schema_: Literal["backend_info/1"] = version("backend_info/1")
    MAX_BYTES: ClassVar[int] = 32 * 2**20
    kind: Name
    robot_radius: float
    turn_deg: float
    forward_m: float
    hfov_deg: float
    step_budget: Count
    map_origin: Point
    map_resolution: Annotated[float, Field(gt=0.0)]
    map_shape: tuple[Count, Count]
    occupancy_b64: Blob
    room_index_b64: Blob
    room_ids: Annotated[list[Name], Field(max_length=MAX_ITEMS)]
    room_types: Annotated[list[Name], Field(max_length=MAX_ITEMS)]
    heatmap: Annotated[dict[Name, float], Field(max_length=MAX_ITEMS)] = {}
    hour: float = 12.0
    episode_id: Name = ""


class SemanticFrame(Message):
    """The simulator's ground-truth semantic view with depth (privileged: on a real
    robot an object detector on the RGB-D camera provides the same observations).

    ``semantic_b64`` holds little-endian int16 ids and ``depth_b64`` little-endian
    float32 z-depth in metres (0 = no return), both row-major ``height × width``.
    ``labels``/``categories`` map a semantic id (as text) to an object's id and
    category, for objects only: every other id is background (floor, wall, nothing).
    """

    schema_: Literal["semantic_frame/1"] = version("semantic_frame/1")
    MAX_BYTES: ClassVar[int] = 32 * 2**20
    width: Annotated[int, Field(ge=1, le=4096)]
    height: Annotated[int, Field(ge=1, le=4096)]
    hfov_deg: float
    pitch_deg: float
    eye_height: float
    max_range: float
    pose: Pose
    semantic_b64: Blob
    depth_b64: Blob
    labels: Annotated[dict[Name, Name], Field(max_length=MAX_ITEMS)] = {}
    categories: Annotated[dict[Name, Name], Field(max_length=MAX_ITEMS)] = {}


class SimVerdict(Message):
    """The simulator's stand-in for a VLM verdict (privileged: it reads the scene)."""

    schema_: Literal["sim_verdict/1"] = version("sim_verdict/1")
    emergency: bool
    emergency_class: EmergencyClass | None
    confidence: Unit
    reasoning: Text
    where: Point | None = None  # the flagged thing's place, as a VLM's box would give it


# --- perception, world, alerts --------------------------------------------------------------


class AudioEvent(Message):
    """A classified window that matched a trigger list."""

    schema_: Literal["audio_event/1"] = version("audio_event/1")
    label: Name
    score: float
    emergency_class: EmergencyClass
    t: float
    window_start: float
    direction: float | None = None  # world frame, radians
    direction_sigma: float | None = None  # radians; None when unknown
    robot_pose: Pose | None = None
    labels: Annotated[list[tuple[Name, float]], Field(max_length=64)] = []
    seq: Count = 0
    # Per start of perception and of the audio source: (epoch, seq) names an event.
    epoch: Annotated[str, Field(max_length=64)] = ""


class Observation(Message):
    """Something the robot found out about a room, for the world model."""

    schema_: Literal["world_observation/1"] = version("world_observation/1")
    # "viewed": a look (at ``position``, facing ``yaw``) that found nothing; ``room`` is
    # where the robot was.
    kind: Literal["room_checked", "person_seen", "room_unreachable", "viewed"]
    room: Name
    t: float
    coverage: Unit = 1.0
    position: Point | None = None
    yaw: float | None = Field(default=None, allow_inf_nan=False)


class WorldRequest(Message):
    """A query to the world model service."""

    schema_: Literal["world_request/1"] = version("world_request/1")
    # "scan": the posterior, with how far the scan of its best room should turn from the
    # robot's pose (``robot`` and ``yaw``).
    op: Literal["posterior", "observe", "reset", "graph", "paths", "scan"]
    observation: Observation | None = None
    robot: Point | None = None
    yaw: float | None = Field(default=None, allow_inf_nan=False)
    # reset: the incident's trigger (epoch, seq); sounds heard before it are forgotten.
    audio_seq: Count | None = None
    audio_epoch: Annotated[str, Field(max_length=64)] = ""
    # reset, to a world model new to an open incident (it restarted): the incident's
    # sounds it may not have heard, and what the search found out so far.
    sounds: Annotated[list[AudioEvent], Field(max_length=64)] = []
    observations: Annotated[list[Observation], Field(max_length=256)] = []


class Posterior(Message):
    """P(room | sounds heard) and the search state: the world model's answer."""

    schema_: Literal["world_posterior/1"] = version("world_posterior/1")
    MAX_BYTES: ClassVar[int] = 1024 * 1024
    rooms: Annotated[dict[Name, float], Field(max_length=MAX_ITEMS)]
    checked: Annotated[list[Name], Field(max_length=MAX_ITEMS)]
    unreachable: Annotated[list[Name], Field(max_length=MAX_ITEMS)]
    best: Name | None
    t: float
    grounding: Name = ""
    mode: Name = ""
    # Where to go to search ``best``: its viewpoint place.
    target: Point | None = None
    # op "scan": degrees the scan there should turn left (None: a full turn).
    scan_deg: float | None = Field(default=None, ge=0, le=360)
    # Whether the world model uses the looks' views (glimpses, partial scans): when not,
    # the tree need not tell it what each empty look had in view.
    tracks_views: bool = True


AlertKind = Literal["emergency", "could_not_verify"]


class Alert(Message):
    """An emergency the robot confirmed; resent until a monitor acknowledges it."""

    schema_: Literal["alert/1"] = version("alert/1")
    MAX_BYTES: ClassVar[int] = 24 * 2**20
    alert_id: Id
    robot_id: Name
    emergency_class: EmergencyClass
    room: Name
    position: Point
    confidence: Unit
    reasoning: Text
    t: float
    image_jpeg_b64: Blob = ""
    trigger_label: Name = ""
    # "could_not_verify": the robot heard trouble but could not verify it (VLM down,
    # timing out, answering nonsense); the image is its best view, for a person to look at.
    kind: AlertKind = "emergency"


class AlertAck(Message):
    """A monitor's acknowledgement of an alert (``by``: who acknowledged)."""

    schema_: Literal["alert_ack/1"] = version("alert_ack/1")
    alert_id: Id
    by: Name = ""


class Outcome(Message):
    """How an incident ended: alert, all clear, out of steps, or failed."""

    schema_: Literal["outcome/1"] = version("outcome/1")
    outcome: Literal["alert", "all_clear", "budget_exhausted", "failed"]
    rooms_checked: Annotated[list[Name], Field(max_length=MAX_ITEMS)]
    steps: Count
    t: float
    alert_room: Name | None = None
    emergency_class: EmergencyClass | None = None
    message: Text = ""


class Health(Message):
    """A component's health state, with counters."""

    schema_: Literal["health/1"] = version("health/1")
    component: Name
    state: Literal["ok", "degraded", "deaf", "dead"]
    t: float
    message: Text = ""
    counters: Annotated[dict[Name, Int], Field(max_length=256)] = {}


class TreeSnapshot(Message):
    """The behaviour tree rendered with each behaviour's status, for monitors."""

    schema_: Literal["tree_snapshot/1"] = version("tree_snapshot/1")
    MAX_BYTES: ClassVar[int] = 1024 * 1024
    tick: Count
    t: float
    ascii: Annotated[str, Field(max_length=512 * 1024)]
    statuses: Annotated[dict[Name, Name], Field(max_length=MAX_ITEMS)] = {}


class AlertSignature(Message):
    """Attachment of a signed alert: the signer's certificate and an ECDSA signature of
    the alert payload (see :mod:`interfaces.security`)."""

    schema_: Literal["alert_signature/1"] = version("alert_signature/1")
    MAX_BYTES: ClassVar[int] = 16384
    cert: Annotated[str, Field(max_length=12288)]  # PEM
    sig: Annotated[str, Field(max_length=1024)]  # base64 DER


# --- skills: one action shape, a typed goal and result per skill --------------------------

G = TypeVar("G", bound=Message)
R = TypeVar("R", bound=Message)
F = TypeVar("F", bound=Message)


class SkillGoal(Message, Generic[G]):
    """A goal for a skill (a query on ``skill/<name>/goal``); ``params`` is its typed goal."""

    schema_: Literal["skill_goal/1"] = version("skill_goal/1")
    goal_id: Id
    skill: Name
    deadline: float
    params: G


class GoalOrigin(Message):
    """Attachment of a goal query: who sent it (the key of the client's liveliness token)
    and a fresh secret that a cancel of the goal must carry (see
    :mod:`interfaces.ownership`)."""

    schema_: Literal["goal_origin/1"] = version("goal_origin/1")
    MAX_BYTES: ClassVar[int] = 1024
    client: Annotated[str, Field(min_length=1, max_length=256)]
    token: Annotated[str, Field(min_length=1, max_length=128)]

    @classmethod
    def new(cls, client: str) -> GoalOrigin:
        return cls(client=client, token=secrets.token_hex(16))

    @classmethod
    def from_attachment(cls, attachment: bytes | None) -> GoalOrigin | None:
        """The origin a goal carries; None when it has none (or a malformed one)."""
        if not attachment:
            return None
        try:
            return decode(cls, attachment)
        except SchemaError:
            return None

    def cancel_attachment(self) -> bytes:
        return GoalCancel(token=self.token).encode()

    def may_cancel(self, attachment: bytes | None) -> bool:
        """Whether a cancel with ``attachment`` comes from this goal's sender."""
        if not attachment:
            return False
        try:
            token = decode(GoalCancel, attachment).token
        except SchemaError:
            return False
        return hmac.compare_digest(token, self.token)


class GoalCancel(Message):
    """Attachment of a cancel: the secret of the goal's origin."""

    schema_: Literal["goal_cancel/1"] = version("goal_cancel/1")
    MAX_BYTES: ClassVar[int] = 1024
    token: Annotated[str, Field(min_length=1, max_length=128)]


class SkillAck(Message):
    """The reply to a goal: accepted, or rejected with a code and the reason."""

    schema_: Literal["skill_ack/1"] = version("skill_ack/1")
    goal_id: GoalId  # "" when the goal was too malformed to have one
    accepted: bool
    code: ErrorCode = ErrorCode.OK
    message: Text = ""


class SkillFeedback(Message, Generic[F]):
    """Progress of a running goal; ``data`` is the skill's typed feedback."""

    schema_: Literal["skill_feedback/1"] = version("skill_feedback/1")
    goal_id: Id
    data: F


class SkillResult(Message, Generic[R]):
    """How a goal ended; ``data`` is the skill's result (partial, or None, on failure)."""

    schema_: Literal["skill_result/1"] = version("skill_result/1")
    goal_id: Id
    status: Literal["succeeded", "failed", "cancelled"]
    code: ErrorCode = ErrorCode.OK
    message: Text = ""
    data: R | None = None


class SkillCancel(Message):
    """Stop the goal with this id."""

    schema_: Literal["skill_cancel/1"] = version("skill_cancel/1")
    goal_id: Id


class ListenGoal(Message):
    """Collect (step mode) or wait for (stream mode) one window of audio."""

    schema_: Literal["listen_goal/1"] = version("listen_goal/1")
    # Stream mode: how long to wait for an event when none is waiting (an event heard since
    # the last listen returned one comes back at once); step mode collects one window.
    wait_s: Annotated[float, Field(ge=0.0, le=60.0)] = 1.0


class ListenResult(Message):
    """The window's audio event when it triggered an emergency class."""

    schema_: Literal["listen_result/1"] = version("listen_result/1")
    event: AudioEvent | None = None  # the window's event, when it triggered
    pose: Pose | None = None  # where the robot listened (step mode)


class NavigateGoal(Message):
    """Drive towards ``target`` for at most ``max_steps`` actions (one leg)."""

    schema_: Literal["navigate_goal/1"] = version("navigate_goal/1")
    target: Point  # metres, map frame
    room: Name | None = None  # the room the target is in (for logs)
    max_steps: Annotated[int, Field(ge=1, le=100_000)] = 10_000  # one leg
    # Arrive within this of ``target`` (None: the skill's own tolerance).
    tolerance: Annotated[float, Field(gt=0.0, le=10.0)] | None = None


class NavigateResult(Message):
    """How far one leg got (sent as partial data when the leg failed)."""

    schema_: Literal["navigate_result/1"] = version("navigate_result/1")
    arrived: bool
    steps: Count
    pose: Pose
    replans: Count = 0


class NavigateFeedback(Message):
    """The robot's pose every few steps of a leg."""

    schema_: Literal["navigate_feedback/1"] = version("navigate_feedback/1")
    steps: Count
    x: float
    y: float
    yaw: float


class ScanGoal(Message):
    """Turn on the spot by ``degrees``."""

    schema_: Literal["scan_goal/1"] = version("scan_goal/1")
    degrees: Annotated[float, Field(gt=0.0, le=720.0)] = 360.0
    direction: Literal["left", "right"] = "left"


class ScanResult(Message):
    """How many turns the scan made and where it ended."""

    schema_: Literal["scan_result/1"] = version("scan_result/1")
    turns: Count
    pose: Pose | None = None


class VerifyGoal(Message):
    """Is there an emergency in view right now?"""

    schema_: Literal["verify_goal/1"] = version("verify_goal/1")
    context: Name = ""  # why the tree asks ("navigate", "scan", "confirm")


class Verdict(Message):
    """What a verifier said about one view."""

    schema_: Literal["verdict/1"] = version("verdict/1")
    outcome: VerifyOutcome
    emergency_class: EmergencyClass | None = None
    confidence: Unit = 0.0
    reasoning: Text = ""
    where: Point | None = None  # where the flagged thing is, when the verifier locates it


class VerifyResult(Message):
    """A verdict about the view from ``pose``, and where that view looked."""

    schema_: Literal["verify_result/1"] = version("verify_result/1")
    MAX_BYTES: ClassVar[int] = 24 * 2**20
    outcome: VerifyOutcome
    emergency_class: EmergencyClass | None = None
    confidence: Unit = 0.0
    reasoning: Text = ""
    pose: Pose
    view_room: Name | None = None  # the room in front of the camera
    view_point: Point  # where the camera's heading meets a wall or its reach
    image_jpeg_b64: Blob = ""  # the view, for positives
    where: Point | None = None  # where the verifier placed what it flagged, if it did
    where_room: Name | None = None  # the room that place is in

    @classmethod
    def of(
        cls,
        verdict: Verdict,
        pose: Pose,
        view_room: str | None,
        view_point: Point,
        image_jpeg_b64: str = "",
        where_room: str | None = None,
    ) -> VerifyResult:
        """The one place a verify result is assembled."""
        return cls(
            outcome=verdict.outcome,
            emergency_class=verdict.emergency_class,
            confidence=verdict.confidence,
            reasoning=verdict.reasoning,
            pose=pose,
            view_room=view_room,
            view_point=view_point,
            image_jpeg_b64=image_jpeg_b64,
            where=verdict.where,
            where_room=where_room,
        )


class AlertGoal(Message):
    """Raise (store, then publish until acknowledged) an alert."""

    schema_: Literal["alert_goal/1"] = version("alert_goal/1")
    MAX_BYTES: ClassVar[int] = 24 * 2**20
    emergency_class: EmergencyClass
    room: Annotated[str, Field(min_length=1, max_length=256)]
    position: Point
    confidence: Unit = 0.0
    reasoning: Text = ""
    image_jpeg_b64: Blob = ""
    trigger_label: Name = ""
    kind: AlertKind = "emergency"
    alert_id: Id | None = None  # a resent alert keeps its id


class AlertResult(Message):
    """The id the alert went out under."""

    schema_: Literal["alert_result/1"] = version("alert_result/1")
    alert_id: Id


class ExploreGoal(Message):
    """Visit rooms (all by default), look around, and build the P-DSG."""

    schema_: Literal["explore_goal/1"] = version("explore_goal/1")
    rooms: Annotated[list[Name], Field(max_length=MAX_ITEMS)] | None = None  # None: all
    return_graph: bool = True


class ExploreFeedback(Message):
    """Exploration progress: the room being visited and what was found so far."""

    schema_: Literal["explore_feedback/1"] = version("explore_feedback/1")
    room: Name
    rooms_visited: Count
    rooms_total: Count
    objects: Count
    steps: Count


class ExploreResult(Message):
    """What exploring found: rooms visited and not, objects, and the P-DSG itself."""

    schema_: Literal["explore_result/1"] = version("explore_result/1")
    MAX_BYTES: ClassVar[int] = 32 * 2**20
    rooms_visited: Annotated[list[Name], Field(max_length=MAX_ITEMS)]
    rooms_unreachable: Annotated[dict[Name, Text], Field(max_length=MAX_ITEMS)]
    objects: Count
    frames: Count
    steps: Count
    saved_to: Annotated[str, Field(max_length=4096)] | None = None
    trajectory: Annotated[list[Point], Field(max_length=1_000_000)] = []
    graph: dict[str, JsonValue] | None = None  # the P-DSG file's document

    @field_validator("graph", mode="before")
    @classmethod
    def _plain_json(cls, graph: Any) -> Any:
        # The graph is built with tuples for points; JSON has lists. NaN has no JSON.
        if graph is None:
            return None
        try:
            return json.loads(json.dumps(graph, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"not a finite JSON document ({exc})") from None


@dataclass(frozen=True)
class SkillSpec(Generic[G, R]):
    """A skill's name and the types of its goal, result and feedback."""

    name: str
    goal: type[G]
    result: type[R]
    feedback: type[Message] | None = None


LISTEN = SkillSpec("listen", ListenGoal, ListenResult)
NAVIGATE = SkillSpec("navigate", NavigateGoal, NavigateResult, NavigateFeedback)
SCAN = SkillSpec("scan", ScanGoal, ScanResult)
VERIFY = SkillSpec("verify", VerifyGoal, VerifyResult)
ALERT = SkillSpec("alert", AlertGoal, AlertResult)
EXPLORE = SkillSpec("explore", ExploreGoal, ExploreResult, ExploreFeedback)
SKILLS: dict[str, SkillSpec[Any, Any]] = {
    s.name: s for s in (LISTEN, NAVIGATE, SCAN, VERIFY, ALERT, EXPLORE)
}


def goal_type(goal: type[G]) -> type[SkillGoal[G]]:
    """``SkillGoal[goal]``, the envelope a skill's goals travel in."""
    return SkillGoal[goal]  # type: ignore[valid-type]


def result_type(result: type[R]) -> type[SkillResult[R]]:
    return SkillResult[result]  # type: ignore[valid-type]


def feedback_type(feedback: type[F]) -> type[SkillFeedback[F]]:
    return SkillFeedback[feedback]  # type: ignore[valid-type]


def payload_types() -> tuple[type[Message], ...]:
    """Every payload type, for the JSON Schema export (``home-emergency schemas``)."""
    plain: list[type[Message]] = [
        Pose,
        AudioFrameHeader,
        ImageHeader,
        StepRequest,
        StepReply,
        BackendInfo,
        BaseInfo,
        VelocityCommand,
        Odometry,
        BaseSafety,
        SemanticFrame,
        SimVerdict,
        AudioEvent,
        Observation,
        WorldRequest,
        Posterior,
        Alert,
        AlertAck,
        Outcome,
        Health,
        TreeSnapshot,
        AlertSignature,
        GoalOrigin,
        GoalCancel,
        SkillAck,
        SkillCancel,
    ]
    for spec in SKILLS.values():
        plain.append(goal_type(spec.goal))
        plain.append(result_type(spec.result))
        if spec.feedback is not None:
            plain.append(feedback_type(spec.feedback))
    return tuple(plain)

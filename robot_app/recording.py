"""Recording a robot's Zenoh traffic to MCAP, and playing it back onto Zenoh.

MCAP (the ``mcap`` library, the format Foxglove opens) keeps each message with
its receive time on a channel named by its key below ``<namespace>/<robot_id>/``
(``alert``, ``state/pose`` …) and a JSON Schema for its type, so a recording
opens in Foxglove with typed fields and plays back here exactly as it came:

* published messages on the chosen keys (default: everything a monitor shows;
  ``sensor/audio`` only when asked, as it is most of the bytes),
* the components' liveliness (channel ``alive/<component>``, up or down),
* the backend's info (channel ``backend/info``: the maps for the floor plan),
  asked for once at the start since it is a query, not a publication.

:class:`Replayer` puts the messages back on the same keys (of the same or
another robot id) at their recorded pace, or faster, declares and drops the
liveliness tokens as recorded, and answers ``backend/info`` queries, so a
monitor or the web view watching the replay shows what it would have shown live.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import zenoh

from interfaces.keys import Keys
from interfaces.messages import (
    Alert,
    AlertAck,
    AudioEvent,
    BackendInfo,
    Health,
    Observation,
    Outcome,
    Pose,
    Posterior,
    TreeSnapshot,
)
from interfaces.session import JSON, attachment_bytes, on_zenoh_thread, payload_bytes, undeclare
from robot_app.errors import UserError

log = logging.getLogger(__name__)

# Keys (below the robot's root) recorded by default: what the monitor shows.
DEFAULT_KEYS = (
    "alert",
    "alert/ack",
    "tree/snapshot",
    "tree/outcome",
    "world/posterior",
    "world/observation",
    "event/audio",
    "health/*",
    "state/pose",
)
AUDIO_KEY = "sensor/audio"
ALIVE = "alive"
# Zenoh drops a put when the link's queue is full; a replay sends bursts faster than
# the robot did (and a slow watcher must not lose the alert), so it waits instead.
_BLOCK = zenoh.CongestionControl.BLOCK
INFO = "backend/info"
OUTCOME = "tree/outcome"
ATTACHMENT = "attachment"

# Message types by payload schema name, for the channels' JSON Schemas.
_TYPES: dict[str, type[Any]] = {
    c.SCHEMA: c
    for c in (
        Alert,
        AlertAck,
        AudioEvent,
        BackendInfo,
        Health,
        Observation,
        Outcome,
        Posterior,
        Pose,
        TreeSnapshot,
    )
}
_LIVELINESS_SCHEMA = {
    "title": "liveliness",
    "description": "A component's Zenoh liveliness token appeared (alive) or went away.",
    "type": "object",
    "properties": {"component": {"type": "string"}, "alive": {"type": "boolean"}},
    "required": ["component", "alive"],
}
_ATT_SCHEMA = {
    "title": "attachment",
    "description": "The Zenoh attachment of the next message on the topic after the prefix "
    "(an alert's signature), base64.",
    "type": "object",
    "properties": {"attachment_b64": {"type": "string"}},
    "required": ["attachment_b64"],
}
_AUDIO_SCHEMA = {
    "title": "audio_frame",
    "description": "An audio frame: the attachment header and the little-endian PCM (base64).",
    "type": "object",
    "properties": {"header": {"type": "object"}, "pcm_b64": {"type": "string"}},
    "required": ["header", "pcm_b64"],
}


def json_schema(schema_name: str) -> dict[str, Any]:
    """The JSON Schema of a payload type (pydantic derives it from the message class)."""
    cls = _TYPES.get(schema_name)
    if cls is not None:
        try:
            import pydantic

            doc: dict[str, Any] = pydantic.TypeAdapter(cls).json_schema()
            doc.setdefault("title", schema_name)
            return doc
        except Exception as exc:  # a type pydantic cannot describe: keep it loose
            log.debug("no JSON Schema for %s: %s", schema_name, exc)
    return {"title": schema_name, "type": "object"}


class Recorder:
    """Writes what arrives on ``keys`` (below the robot's root) to an MCAP file."""

    def __init__(
        self,
        session: zenoh.Session,
        robot: Keys,
        out: Path,
        keys: Iterable[str] = DEFAULT_KEYS,
        audio: bool = False,
        liveliness: bool = True,
        info: bool = True,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        self.session = session
        self.robot = robot
        self.out = Path(out)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        # Written next to the target and renamed when finished: a crash leaves no
        # half-written file under the final name. open() honours the umask.
        self._part = self.out.with_name(f".{self.out.name}.part")
        self._file: IO[bytes] = open(self._part, "wb")  # noqa: SIM115 (closed in close())
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="home-emergency")
        self._writer.add_metadata(
            "home-emergency", {"namespace": robot.namespace, "robot_id": robot.robot_id}
        )
        self._lock = threading.Lock()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq = 0
        self.counts: dict[str, int] = {}
        self._closed = False
        prefix = robot.root + "/"
        self._prefix = prefix
        self._queue: queue.SimpleQueue[tuple[str, bytes, bytes | None, int] | None] = (
            queue.SimpleQueue()
        )
        self._writer_thread = threading.Thread(target=self._drain, name="recorder", daemon=True)
        self._writer_thread.start()

        chosen = list(keys) + ([AUDIO_KEY] if audio and AUDIO_KEY not in keys else [])
        # On Zenoh's own thread: each message is stamped and written in the order it
        # arrived (a Python handler thread per sample could reorder them).
        self._subs: list[Any] = [
            session.declare_subscriber(prefix + k, on_zenoh_thread(self._on_sample)) for k in chosen
        ]
        if liveliness:
            self._subs.append(
                session.liveliness().declare_subscriber(
                    robot.alive_all, self._on_alive, history=True
                )
            )
        self._info_thread: threading.Thread | None = None
        if info:
            self._info_thread = threading.Thread(target=self._fetch_info, daemon=True)
            self._info_thread.start()

    # --- writing -----------------------------------------------------------------

    def _channel(self, topic: str, schema_name: str, schema: dict[str, Any]) -> int:
        if schema_name not in self._schemas:
            self._schemas[schema_name] = self._writer.register_schema(
                name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()
            )
        key = f"{topic}\0{schema_name}"
        if key not in self._channels:
            self._channels[key] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=self._schemas[schema_name]
            )
        return self._channels[key]

    def write(
        self,
        topic: str,
        data: bytes,
        schema_name: str,
        schema: dict[str, Any],
        t_ns: int | None = None,
    ) -> None:
        now = time.time_ns() if t_ns is None else t_ns
        with self._lock:
            if self._closed:
                return
            channel = self._channel(topic, schema_name, schema)
            self._seq += 1
            self._writer.add_message(channel, now, data, now, self._seq)
            self.counts[topic] = self.counts.get(topic, 0) + 1

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # On Zenoh's thread: stamp and queue only; the writer thread does the rest.
        self._queue.put(
            (str(sample.key_expr), payload_bytes(sample), attachment_bytes(sample), time.time_ns())
        )

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                self._record(*item)
            except Exception:  # one bad message must not end the recording
                log.exception("record: could not write a message on %s", item[0])

    def _record(self, key: str, data: bytes, attachment: bytes | None, t_ns: int) -> None:
        topic = key[len(self._prefix) :] if key.startswith(self._prefix) else key
        if topic.startswith(ALIVE + "/"):
            self.write(topic, data, "liveliness", _LIVELINESS_SCHEMA, t_ns)
            return
        if topic == AUDIO_KEY:
            doc = {
                "header": json.loads(attachment or b"{}"),
                "pcm_b64": base64.b64encode(data).decode(),
            }
            self.write(topic, json.dumps(doc).encode(), "audio_frame", _AUDIO_SCHEMA, t_ns)
            return
        try:
            name = json.loads(data).get("schema", "unknown")
        except (ValueError, AttributeError):
            log.debug("record: %s is not a JSON object; not recorded", key)
            return
        if attachment:
            # An alert's signature rides in the attachment: kept on its own channel,
            # written just before its message, so a replayed alert still verifies.
            doc = {"attachment_b64": base64.b64encode(attachment).decode()}
            # 1 ns earlier: readers order by time, and equal times in any order.
            self.write(
                f"{ATTACHMENT}/{topic}",
                json.dumps(doc).encode(),
                "attachment",
                _ATT_SCHEMA,
                t_ns - 1,
            )
        self.write(topic, data, str(name), json_schema(str(name)), t_ns)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        component = str(sample.key_expr).rsplit("/", 1)[-1]
        doc = {"component": component, "alive": sample.kind == zenoh.SampleKind.PUT}
        self._queue.put((f"{ALIVE}/{component}", json.dumps(doc).encode(), None, time.time_ns()))

    def _fetch_info(self) -> None:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not self._closed:
            try:
                for reply in self.session.get(self.robot.backend_info, timeout=2.0):
                    if reply.ok is not None:
                        self._queue.put((INFO, payload_bytes(reply.ok), None, time.time_ns()))
                        return
            except zenoh.ZError as exc:
                log.debug("record: backend info: %s", exc)
            time.sleep(0.1)

    def close(self) -> Path:
        """Finish the file (its index and summary) and move it to its name."""
        undeclare(*self._subs)
        self._queue.put(None)
        self._writer_thread.join()
        with self._lock:
            if self._closed:
                return self.out
            self._closed = True
            self._writer.finish()  # type: ignore[no-untyped-call]
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
        os.replace(self._part, self.out)
        return self.out


@dataclass(frozen=True)
class Recorded:
    topic: str
    log_time_ns: int
    data: bytes


def read_recording(path: Path) -> tuple[dict[str, str], list[Recorded]]:
    """The recording's metadata and its messages in time order."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            meta: dict[str, str] = {}
            for m in reader.iter_metadata():
                if m.name == "home-emergency":
                    meta = dict(m.metadata)
            messages = [
                Recorded(channel.topic, message.log_time, message.data)
                for _, channel, message in reader.iter_messages(log_time_order=True)
            ]
    except (McapError, ValueError, EOFError) as exc:
        raise UserError(f"{path}: not a readable MCAP recording ({exc})") from None
    return meta, messages


class Replayer:
    """Puts a recording back on Zenoh for ``robot`` at ``speed`` times the recorded pace."""

    def __init__(self, session: zenoh.Session, robot: Keys, path: Path) -> None:
        self.session = session
        self.robot = robot
        self.meta, self.messages = read_recording(path)
        self._tokens: dict[str, Any] = {}
        self._attachments: dict[str, bytes] = {}
        self._info: bytes | None = next((m.data for m in self.messages if m.topic == INFO), None)
        self._queryable: Any = None
        if self._info is not None:
            self._queryable = session.declare_queryable(robot.backend_info, self._answer_info)
        self.sent = 0

    def _answer_info(self, query: zenoh.Query) -> None:
        try:
            if self._info is not None:
                query.reply(self.robot.backend_info, self._info, encoding=JSON)
        finally:
            query.drop()  # type: ignore[no-untyped-call]

    def timeline(self) -> Iterator[Recorded]:
        return iter(m for m in self.messages if m.topic != INFO)

    def play(
        self,
        speed: float = 1.0,
        stop: Callable[[], bool] | None = None,
        until_outcome: bool = False,
    ) -> int:
        """Send every message (``until_outcome``: up to the first outcome); ``speed`` 0
        sends them as fast as possible. Returns the count."""
        messages = list(self.timeline())
        if not messages:
            return 0
        t0 = messages[0].log_time_ns
        start = time.monotonic()
        for m in messages:
            if stop is not None and stop():
                break
            if speed > 0:
                due = start + (m.log_time_ns - t0) / 1e9 / speed
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)  # pacing the replay itself, not synchronisation
            self._send(m)
            self.sent += 1
            if until_outcome and m.topic == OUTCOME:
                break
        return self.sent

    def _send(self, m: Recorded) -> None:
        root = self.robot.root
        if m.topic.startswith(ATTACHMENT + "/"):
            doc = json.loads(m.data)
            self._attachments[m.topic[len(ATTACHMENT) + 1 :]] = base64.b64decode(
                doc["attachment_b64"]
            )
            return
        if m.topic.startswith(ALIVE + "/"):
            doc = json.loads(m.data)
            component = str(doc["component"])
            if doc.get("alive") and component not in self._tokens:
                self._tokens[component] = self.session.liveliness().declare_token(
                    self.robot.alive(component)
                )
            elif not doc.get("alive") and component in self._tokens:
                undeclare(self._tokens.pop(component))
        elif m.topic == AUDIO_KEY:
            doc = json.loads(m.data)
            self.session.put(
                f"{root}/{m.topic}",
                base64.b64decode(doc["pcm_b64"]),
                attachment=json.dumps(doc["header"]).encode(),
                congestion_control=_BLOCK,
            )
        else:
            self.session.put(
                f"{root}/{m.topic}",
                m.data,
                encoding=JSON,
                attachment=self._attachments.pop(m.topic, None),
                congestion_control=_BLOCK,
            )

    def close(self) -> None:
        undeclare(*self._tokens.values())
        self._tokens.clear()
        if self._queryable is not None:
            undeclare(self._queryable)


def summary(path: Path) -> str:
    meta, messages = read_recording(path)
    counts: dict[str, int] = {}
    for m in messages:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    span = (messages[-1].log_time_ns - messages[0].log_time_ns) / 1e9 if messages else 0.0
    topics = ", ".join(f"{t} {n}" for t, n in sorted(counts.items()))
    robot = meta.get("robot_id", "?")
    return f"{path}: robot {robot!r}, {len(messages)} messages over {span:.1f} s ({topics})"


# --- the application's uses: a recorded episode, the benchmark, the commands ---------


def record_episode(
    scene: Any, episode: Any, cfg: Any, out: Path, audio: bool = False, sim: Any = None
) -> Any:
    """Run one simulated episode in this process and record it (``demo --record``)."""
    from interfaces.session import ZenohSettings, open_session
    from robot_app.launch import run_episode

    keys = Keys()
    with open_session(ZenohSettings()) as session:
        recorder = Recorder(session, keys, out, audio=audio)
        try:
            # The backend answers the recorder's info query as soon as it is up.
            run = run_episode(scene, episode, cfg, sim, session=session)
        finally:
            recorder.close()
    return run


class RecordingRunner:
    """``bench --record DIR``: the ``ours`` episode runner, recording the chosen episodes.

    A plain object (not a closure) so the benchmark can hand it to worker processes.
    """

    def __init__(self, out_dir: Path, episode_ids: str = "") -> None:
        self.out_dir = Path(out_dir)
        self.ids = frozenset(i.strip() for i in episode_ids.split(",") if i.strip())

    def __call__(self, scene: Any, episode: Any, cfg: Any, sim: Any = None) -> Any:
        from robot_app.launch import run_episode

        # ``sim``: the benchmark's simulator settings (its direction noise), as for
        # the plain runner.
        if self.ids and episode.id not in self.ids:
            return run_episode(scene, episode, cfg, sim)
        name = "".join(c if c.isalnum() or c in "-_." else "_" for c in str(episode.id))
        return record_episode(scene, episode, cfg, self.out_dir / f"{name}.mcap", sim=sim)


def add_record_arguments(p: Any) -> None:
    from robot_app.monitor import add_connection_arguments

    add_connection_arguments(p)
    p.add_argument("--out", type=Path, required=True, metavar="FILE.mcap")
    p.add_argument(
        "--keys",
        default=",".join(DEFAULT_KEYS),
        help="keys below the robot's root to record, comma-separated, wildcards allowed "
        f"(default: {','.join(DEFAULT_KEYS)})",
    )
    p.add_argument("--audio", action="store_true", help=f"also record {AUDIO_KEY} (large)")
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long")
    p.add_argument("--until-outcome", action="store_true", help="stop after the first outcome")


def add_replay_arguments(p: Any) -> None:
    p.add_argument("file", type=Path, metavar="FILE.mcap")
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="listen here for monitors, e.g. tcp/127.0.0.1:7447 (default: that one)",
    )
    p.add_argument(
        "--connect", action="append", default=[], metavar="ENDPOINT", help="or connect here"
    )
    p.add_argument(
        "--robot-id", default=None, help="replay as this robot (default: the recorded one)"
    )
    p.add_argument("--namespace", default=None)
    p.add_argument(
        "--speed", type=float, default=1.0, help="times the recorded pace; 0 = at once (default 1)"
    )
    p.add_argument(
        "--wait-for-monitor",
        type=float,
        default=10.0,
        metavar="S",
        help="wait up to S seconds for a subscriber to the robot's alerts before playing "
        "(default 10; 0 to start at once)",
    )
    p.add_argument(
        "--until-outcome",
        action="store_true",
        help="stop after the first outcome (leave out the components shutting down)",
    )
    p.add_argument(
        "--linger",
        type=float,
        default=3.0,
        metavar="S",
        help="keep serving this long after the last message (default 3; -1 until Ctrl-C)",
    )


def record_main(args: Any) -> int:
    import signal

    from robot_app.monitor import connect, session_settings

    settings = session_settings(args, "record")
    keys = Keys(args.robot_id, args.namespace)
    chosen = [k.strip() for k in args.keys.split(",") if k.strip()]
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    outcome = threading.Event()
    with connect(settings, args.wait_s, "record") as session:
        recorder = Recorder(session, keys, args.out, chosen, audio=args.audio)

        def on_outcome(_sample: zenoh.Sample) -> None:
            outcome.set()

        watch = session.declare_subscriber(keys.outcome, on_zenoh_thread(on_outcome))
        print(f"record: recording robot {args.robot_id!r} to {args.out}", flush=True)
        end = time.monotonic() + args.seconds if args.seconds > 0 else None
        while not stop.is_set():
            if end is not None and time.monotonic() >= end:
                break
            if args.until_outcome and outcome.is_set():
                break
            stop.wait(0.1)
        undeclare(watch)
        recorder.close()
    print(summary(args.out), flush=True)
    return 0


def replay_main(args: Any) -> int:
    import signal

    from interfaces.session import ZenohSettings, open_session

    if not args.file.is_file():
        raise UserError(f"{args.file}: no such recording")
    meta, _ = read_recording(args.file)
    robot_id = args.robot_id or meta.get("robot_id", "robot")
    keys = Keys(robot_id, args.namespace or meta.get("namespace", "homeemergency"))
    listen = tuple(args.listen) or (() if args.connect else ("tcp/127.0.0.1:7447",))
    settings = ZenohSettings(
        mode="client" if args.connect and not listen else "peer",
        listen=listen,
        connect=tuple(args.connect),
        robot_id=robot_id,
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        session = open_session(settings, wait_s=5.0)
    except zenoh.ZError as exc:
        where = ", ".join(listen + tuple(args.connect))
        reason = str(exc).split(" at ", 1)[0]
        raise UserError(f"replay: cannot open {where} ({reason})", code=1) from None
    with session:
        player = Replayer(session, keys, args.file)
        probe = session.declare_publisher(keys.alert)
        where = ", ".join(listen + tuple(args.connect))
        print(f"replay: {summary(args.file)}; serving robot {robot_id!r} on {where}", flush=True)
        deadline = time.monotonic() + args.wait_for_monitor
        while (
            args.wait_for_monitor > 0
            and not probe.matching_status.matching  # type: ignore[attr-defined]
            and time.monotonic() < deadline
            and not stop.is_set()
        ):
            stop.wait(0.05)
        n = player.play(args.speed, stop=stop.is_set, until_outcome=args.until_outcome)
        print(f"replay: sent {n} messages", flush=True)
        # Closing the session at once would drop what is still queued for sending
        # (the last messages: the alert, the outcome); a watcher may also still ask
        # for the map.
        stop.wait(args.linger) if args.linger >= 0 else stop.wait()
        # Undeclared only now: undeclaring it before playing was seen to drop the
        # routes to a client's subscription on the same key (zenoh 1.10).
        undeclare(probe)
        player.close()
    return 0

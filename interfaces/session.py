"""Opening Zenoh sessions with safe defaults, and receiving messages safely.

Zenoh's own defaults listen on every interface and scout by multicast. Here a
session is a peer with multicast and gossip scouting off and only the
endpoints a config names (none at all for the embedded, in-process default).
Deployments that want scouting, routers or TLS say so in a JSON5 file
(examples in ``config/deploy/zenoh-*.json5``).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import zenoh

from interfaces.security import TlsFiles, exposed_plaintext
from interfaces.validation import DocumentError, clip

log = logging.getLogger(__name__)

M = TypeVar("M")
_T = TypeVar("_T")


@dataclass(frozen=True)
class ZenohSettings:
    """What a component needs to join the robot's Zenoh network.

    Without ``config_file`` the fields are the whole config. With one, the file
    is honoured as given: ``listen`` and ``connect`` only add endpoints to the
    file's, ``mode`` applies only where the file names none, and what the file
    leaves unset gets this project's safe value (scouting off, no listening,
    the 2 s lease) rather than Zenoh's (multicast on, listening on every interface).
    """

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    gossip_scouting: bool = False
    # Lease after which a silent (hung) peer is declared gone; Zenoh's default is 10 s.
    lease_ms: int = 2000
    # A JSON5 file with a full Zenoh config (e.g. mutual TLS and access control).
    config_file: str = ""
    namespace: str = "homeemergency"
    robot_id: str = "robot"

    def defaults(self) -> dict[str, Any]:
        """Config paths this project sets when nothing else says otherwise."""
        return {
            "mode": self.mode,
            "listen/endpoints": [],
            "connect/endpoints": [],
            "scouting/multicast/enabled": self.multicast_scouting,
            "scouting/gossip/enabled": self.gossip_scouting,
            "transport/link/tx/lease": self.lease_ms,
        }


def _get(conf: zenoh.Config, key: str) -> Any:
    return json.loads(conf.get_json(key))


def build_config(settings: ZenohSettings, quiet: bool = False) -> zenoh.Config:
    if settings.config_file:
        if not Path(settings.config_file).is_file():
            raise FileNotFoundError(f"zenoh config file {settings.config_file!r} does not exist")
        conf = zenoh.Config.from_file(settings.config_file)
    else:
        conf = zenoh.Config()
    zenoh_default = zenoh.Config()
    for key, value in settings.defaults().items():
        # Unset in the file (Zenoh reports its built-in default): the project's safe value.
        if _get(conf, key) == _get(zenoh_default, key):
            conf.insert_json5(key, json.dumps(value))
    added = []
    for what, extra in (("listen", settings.listen), ("connect", settings.connect)):
        if not extra:
            continue
        have = _get(conf, f"{what}/endpoints")
        if not isinstance(have, list):
            raise ValueError(
                f"zenoh config {settings.config_file}: {what}/endpoints is per mode; "
                f"give --{what} endpoints in the file instead"
            )
        conf.insert_json5(
            f"{what}/endpoints", json.dumps(have + [e for e in extra if e not in have])
        )
        added.append(f"--{what} {' '.join(extra)}")
    if quiet:
        return conf
    if settings.config_file and added:
        log.info("zenoh: %s as given, plus %s", settings.config_file, "; ".join(added))
    warn_exposed(conf, settings.config_file or "the command line")
    return conf


def listen_endpoints(conf: zenoh.Config) -> list[str]:
    eps = _get(conf, "listen/endpoints")
    if isinstance(eps, dict):
        mode = _get(conf, "mode") or "peer"
        eps = eps.get(mode, [])
    return [str(e) for e in eps or []]


def warn_exposed(conf: zenoh.Config, source: str) -> list[str]:
    """Warn about endpoints other machines can reach without TLS; returns them."""
    exposed = exposed_plaintext(listen_endpoints(conf))
    if exposed:
        log.warning(
            "zenoh: listening on %s without TLS (from %s): anyone who can reach it can read "
            "the robot's sensors and command it; use `home-emergency certs` and a tls/ endpoint",
            ", ".join(exposed),
            source,
        )
    return exposed


def open_session(settings: ZenohSettings | None = None, wait_s: float = 30.0) -> zenoh.Session:
    """A Zenoh session for ``settings`` (embedded, no sockets, when it names no endpoints).

    A client cannot open before the peer it connects to listens; processes of
    one robot start in any order, so a client retries for up to ``wait_s``.
    """
    settings = settings or ZenohSettings()
    conf = build_config(settings)
    conf_mode = _get(conf, "mode")
    deadline = time.monotonic() + wait_s
    delay = 0.1
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError as exc:
            if conf_mode != "client" or time.monotonic() + delay > deadline:
                raise
            log.info("zenoh: %s; retrying in %.1f s", exc, delay)
            time.sleep(delay)
            delay = min(2.0, delay * 2)
            conf = build_config(settings, quiet=True)


@dataclass
class DropCounter:
    """Counts messages dropped because they did not decode; thread-safe."""

    dropped: int = 0
    last_error: str = ""
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add(self, error: str) -> None:
        with self._lock:
            self.dropped += 1
            self.last_error = error


class RateLimitedLog:
    """Warnings that repeat are logged at most ``burst`` times per ``period_s`` per topic.

    A peer sending garbage in a loop would otherwise fill the journal; the count of
    lines held back is logged with the next line let through.
    """

    def __init__(self, logger: logging.Logger, burst: int = 5, period_s: float = 10.0) -> None:
        self.logger = logger
        self.burst = burst
        self.period_s = period_s
        self._lock = threading.Lock()
        self._windows: dict[str, tuple[float, int, int]] = {}  # topic: (start, logged, held)

    def warning(self, topic: str, detail: str) -> None:
        """Log ``topic: detail`` (both escaped and clipped) unless the topic is over its rate."""
        now = time.monotonic()
        with self._lock:
            start, logged, held = self._windows.get(topic, (now, 0, 0))
            if now - start > self.period_s:
                start, logged = now, 0
            if logged >= self.burst:
                self._windows[topic] = (start, logged, held + 1)
                return
            self._windows[topic] = (start, logged + 1, 0)
            if len(self._windows) > 1000:  # topics come from the wire too: keep the map bounded
                self._windows.clear()
        tail = f" ({held} similar lines held back)" if held else ""
        self.logger.warning("%s: %s%s", clip(topic), clip(detail, 400), tail)


_drops = RateLimitedLog(log)


def safe_handler(
    decoder: Callable[[zenoh.Sample], M],
    handler: Callable[[M], None],
    name: str,
    counter: DropCounter | None = None,
) -> Callable[[zenoh.Sample], None]:
    """Wrap a subscriber callback: malformed samples are logged and dropped.

    Zenoh runs callbacks on its own threads, where an exception would only be
    printed and lost; here a decode error is counted and logged (escaped, clipped
    and rate-limited) with the key, and an error in ``handler`` itself is logged
    with its traceback.
    """

    def callback(sample: zenoh.Sample) -> None:
        try:
            msg = decoder(sample)
        except (DocumentError, ValueError, UnicodeDecodeError) as exc:
            if counter is not None:
                counter.add(clip(str(exc), 300))
            # Rate-limited per subscriber, not per key: a peer can invent keys without end.
            _drops.warning(f"{name}: dropped malformed message", f"on {sample.key_expr}: {exc}")
            return
        try:
            handler(msg)
        except Exception:
            log.exception("%s: handler failed on %s", name, clip(str(sample.key_expr)))

    return callback


def declare_queryable(
    session: zenoh.Session,
    key: str,
    handler: Callable[[zenoh.Query], None],
    direct: bool = False,
) -> zenoh.Queryable[None]:
    """A queryable whose queries are always answered, and end as soon as the handler returns.

    A handler that raises (a malformed request: :class:`DocumentError`, or a bug)
    gets an error reply sent for it with one clipped line, so no querier waits out
    its timeout for nothing; bad requests are logged rate-limited, bugs with their
    traceback.

    Zenoh finalises a query when the Python object is released; a traceback or
    a log record that keeps it alive (pytest's log capture does) would leave
    the querier waiting for its full timeout. Dropping it explicitly avoids that.

    ``direct``: run the handler on Zenoh's thread (in one process, on the querier's)
    instead of handing each query to a Python thread. Only for handlers that
    compute and answer without waiting on anything but their own short locks.
    """

    def callback(query: zenoh.Query) -> None:
        try:
            handler(query)
        except DocumentError as exc:
            _drops.warning(f"{key}: bad request", str(exc))
            _reply_err(query, clip(str(exc), 300))
        except Exception as exc:
            log.exception("%s: query handler failed", key)
            _reply_err(query, clip(f"INTERNAL: {type(exc).__name__}: {exc}", 300))
        finally:
            query.drop()  # type: ignore[no-untyped-call]

    if direct:
        return session.declare_queryable(key, on_zenoh_thread(callback))
    return session.declare_queryable(key, callback)


def _reply_err(query: zenoh.Query, message: str) -> None:
    try:
        query.reply_err(message.encode())
    except zenoh.ZError as exc:  # already answered, or the session is closing
        log.debug("reply_err: %s", exc)


def on_zenoh_thread(fn: Callable[[_T], Any]) -> zenoh.handlers.Callback[_T]:
    """A handler that runs on Zenoh's own thread; ``fn`` must be quick and never block.

    zenoh-python's default (indirect) callback hands every sample, reply or query
    to a Python thread (a new one per ``get``), which in one process costs more
    than the work itself. Used for handlers that only decode and store.
    """
    return zenoh.handlers.Callback(fn, indirect=False)


def undeclare(*entities: Any) -> None:
    """Undeclare Zenoh entities, ignoring those whose session is already closed."""
    for entity in entities:
        try:
            entity.undeclare()
        except (zenoh.ZError, RuntimeError) as exc:
            # ZError: the session is closed; RuntimeError: a callback is using it right now.
            log.debug("undeclare %s: %s", type(entity).__name__, exc)


def payload_bytes(sample: zenoh.Sample | zenoh.Query) -> bytes:
    payload = sample.payload
    return payload.to_bytes() if payload is not None else b""


def attachment_bytes(sample: zenoh.Sample | zenoh.Query) -> bytes | None:
    att = sample.attachment
    return att.to_bytes() if att is not None else None


JSON = zenoh.Encoding.APPLICATION_JSON


@dataclass(frozen=True)
class Security:
    """What a session's config says about authentication (for signing, audit records)."""

    tls: TlsFiles | None = None  # this participant's certificate, key and the CA
    mutual: bool = False  # mutual TLS: every peer presents a certificate of the CA
    access_control: bool = False  # this process enforces the access-control rules

    @property
    def authenticated(self) -> bool:
        """Peers are authenticated by certificate (and the hub enforces the role table)."""
        return self.tls is not None and self.mutual


def security_of(settings: ZenohSettings) -> Security:
    conf = build_config(settings, quiet=True)

    def text(key: str) -> str:
        value = _get(conf, f"transport/link/tls/{key}")
        return str(value) if value else ""

    cert = text("connect_certificate") or text("listen_certificate")
    key = text("connect_private_key") or text("listen_private_key")
    ca = text("root_ca_certificate")
    tls = TlsFiles(ca, cert, key) if ca and cert and key else None
    return Security(
        tls=tls,
        mutual=bool(_get(conf, "transport/link/tls/enable_mtls")),
        access_control=bool(_get(conf, "access_control/enabled")),
    )

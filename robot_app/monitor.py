"""``home-emergency monitor``: watch a robot over Zenoh, acknowledge its alerts.

Everything a robot publishes (tree snapshot, incident timeline, posterior by
room, pose, health and liveliness of every component, alerts with their
state, outcomes) goes into one :class:`~robot_app.monitor_state.MonitorState`,
shown three ways:

* a full-screen terminal view (when stdout is a terminal; ``--plain`` for lines),
* one timestamped line per timeline entry (``--plain``, or ``--json`` for objects),
* a live web page with the floor plan (``--web [HOST:]PORT``, loopback by default).

Alerts are republished by the robot until acknowledged; each is shown once.
``--ack`` acknowledges every alert whose origin is verified, which empties the
robot's outbox; ``--save-images DIR`` writes each alert's camera image as a
JPEG. An alert is verified when it carries a signature by a certificate of
the robot's CA (``--ca``, or the ``root_ca_certificate`` of the ``--zenoh``
config) whose role may raise alerts; anything else is shown, flagged
UNVERIFIED, and never acknowledged.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO, TypeVar

import zenoh

from interfaces.files import atomic_write_bytes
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
    SchemaError,
    TreeSnapshot,
    decode,
)
from interfaces.security import AlertVerifier, TlsFiles
from interfaces.session import (
    JSON,
    ZenohSettings,
    attachment_bytes,
    on_zenoh_thread,
    open_session,
    payload_bytes,
    security_of,
    undeclare,
)
from robot_app.errors import UserError
from robot_app.monitor_state import AlertView, Entry, MonitorState

log = logging.getLogger(__name__)

M = TypeVar("M")


def add_connection_arguments(p: argparse.ArgumentParser) -> None:
    """How a watching tool (monitor, record) finds the robot."""
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="the robot's Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (what `run --listen` opened)",
    )
    p.add_argument(
        "--zenoh",
        type=Path,
        help="a Zenoh JSON5 config file, honoured as given (--connect adds to it), "
        "e.g. zenoh-monitor.json5 from `home-emergency certs`",
    )
    p.add_argument(
        "--robot-id", default=None, help="the robot's id in the keys (default: the config's)"
    )
    p.add_argument("--namespace", default="homeemergency")
    p.add_argument(
        "--wait-s",
        type=float,
        default=5.0,
        help="how long to keep trying to reach the endpoint before giving up (default 5)",
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_connection_arguments(p)
    p.add_argument(
        "--ca",
        type=Path,
        help="the robot's CA certificate, to verify alert signatures "
        "(default: the --zenoh config's root_ca_certificate)",
    )
    p.add_argument(
        "--ack", action="store_true", help="acknowledge every alert received (and verified)"
    )
    p.add_argument("--plain", action="store_true", help="timestamped lines, not the full screen")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument(
        "--web",
        nargs="?",
        const="127.0.0.1:8765",
        metavar="[HOST:]PORT",
        help="also serve a live page (default 127.0.0.1:8765; loopback unless HOST says otherwise)",
    )
    p.add_argument(
        "--save-images", type=Path, metavar="DIR", help="write each alert's camera image here"
    )
    p.add_argument(
        "--seconds", type=float, default=0.0, help="stop after this long (default: until Ctrl-C)"
    )
    p.add_argument(
        "--until-outcome", action="store_true", help="stop after the first outcome (scripts, tests)"
    )


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)[:60] or "x"


class Monitor:
    """Zenoh subscribers that fill a :class:`MonitorState` (and optionally acknowledge).

    ``as_json``: also print each timeline entry, as a line (False) or a JSON
    object (True); None prints nothing (the views read :attr:`state`).
    ``verify``: checks an alert's origin from its payload and attachment
    (``None`` if genuine, else why not); alerts failing it are shown as
    UNVERIFIED and not acknowledged. ``None`` trusts every alert: only for a
    monitor sharing the robot's own in-process session.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        ack: bool = False,
        as_json: bool | None = None,
        name: str = "monitor",
        verify: Callable[[bytes, bytes | None], str | None] | None = None,
        state: MonitorState | None = None,
        save_images: Path | None = None,
    ) -> None:
        self.session = session
        self.keys = keys
        self.ack = ack
        self.name = name
        self.verify = verify
        self.unverified = 0  # copies received that failed verification
        self.save_images = save_images
        self.state = state or MonitorState(robot_id=keys.robot_id)
        if as_json is not None:
            self.state.on_entry = LinePrinter(self.state, as_json)
        self._stop = threading.Event()
        self._subs: list[Any] = [
            session.declare_subscriber(keys.alert, on_zenoh_thread(self._on_alert_sample)),
            session.declare_subscriber(keys.alert_ack, self._guard(AlertAck, self.state.add_ack)),
            session.declare_subscriber(keys.outcome, self._guard(Outcome, self.state.add_outcome)),
            session.declare_subscriber(
                keys.world_posterior, self._guard(Posterior, self.state.add_posterior)
            ),
            session.declare_subscriber(keys.health_all, self._guard(Health, self.state.add_health)),
            session.declare_subscriber(
                keys.tree_snapshot, self._guard(TreeSnapshot, self.state.add_tree)
            ),
            session.declare_subscriber(keys.pose, self._guard(Pose, self.state.add_pose)),
            session.declare_subscriber(
                keys.audio_event, self._guard(AudioEvent, self.state.add_event)
            ),
            session.declare_subscriber(
                keys.world_observation, self._guard(Observation, self.state.add_observation)
            ),
            session.liveliness().declare_subscriber(keys.alive_all, self._on_alive, history=True),
        ]
        # The floor plan comes from the backend's info (a query): ask until it answers.
        self._info_thread = threading.Thread(target=self._fetch_info, name="monitor-info")
        self._info_thread.daemon = True
        self._info_thread.start()

    @property
    def alerts(self) -> list[Alert]:
        """The verified (or trusted) alerts, each once."""
        return [v.alert for v in self.state.alerts.values() if not v.unverified]

    def _guard(self, cls: type[M], handler: Callable[[M], Any]) -> Any:
        """Decode, then hand over; on Zenoh's own thread, so messages are taken in
        the order they arrived (an alert before the outcome that follows it)."""

        def callback(sample: zenoh.Sample) -> None:
            try:
                msg = decode(cls, payload_bytes(sample))  # type: ignore[type-var]
            except (SchemaError, ValueError) as exc:
                self.state.add_malformed(str(sample.key_expr), str(exc))
                return
            try:
                handler(msg)
            except Exception:  # a view bug must not kill Zenoh's thread silently
                log.exception("monitor: handling %s failed", sample.key_expr)

        return on_zenoh_thread(callback)

    def _fetch_info(self) -> None:
        tries = 0
        while not self._stop.is_set() and self.state.info is None:
            tries += 1
            try:
                for reply in self.session.get(self.keys.backend_info, timeout=2.0):
                    if reply.ok is not None:
                        info = decode(BackendInfo, payload_bytes(reply.ok))
                        self.state.add_info(info)
                        return
            except (zenoh.ZError, SchemaError, ValueError) as exc:
                log.debug("backend info not available: %s", exc)
            # Often at first (the robot may be starting too), then every second.
            self._stop.wait(0.1 if tries < 50 else 1.0)

    def _on_alert_sample(self, sample: zenoh.Sample) -> None:
        payload = payload_bytes(sample)
        try:
            alert = decode(Alert, payload)
        except (SchemaError, ValueError) as exc:
            self.state.add_malformed(str(sample.key_expr), str(exc))
            return
        why = self.verify(payload, attachment_bytes(sample)) if self.verify else None
        try:
            self._on_alert(alert, why)
        except Exception:
            log.exception("monitor: handling an alert failed")

    def _on_alert(self, alert: Alert, unverified: str | None = None) -> None:
        if unverified is not None:
            self.unverified += 1
            if len(self.state.alerts) >= 1000 and alert.alert_id not in self.state.alerts:
                return  # a flood of forged ids must not grow the monitor without bound
        image = ""
        if alert.alert_id not in self.state.alerts and self.save_images is not None:
            image = self._save_image(alert)  # before it is shown, so the line can say where
        view = self.state.add_alert(alert, image_path=image, unverified=unverified or "")
        if self.ack and not view.unverified:
            # Every copy is answered: the robot resends until an acknowledgement reaches it.
            ack = AlertAck(alert_id=alert.alert_id, by=self.name)
            if view.acked_at is None:
                self.state.add_ack(ack)  # shown before the robot can act on it
            self.session.put(self.keys.alert_ack, ack.encode(), encoding=JSON)

    def _save_image(self, a: Alert) -> str:
        jpeg = AlertView(a, 0.0).image_jpeg()
        if not jpeg or self.save_images is None:
            return ""
        stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(a.t))
        name = f"{stamp}-{_safe_name(a.emergency_class)}-{_safe_name(a.room)}-"
        path = self.save_images / f"{name}{_safe_name(a.alert_id)}.jpg"
        try:
            atomic_write_bytes(path, jpeg)
        except OSError as exc:
            log.error("monitor: cannot save the alert image to %s: %s", path, exc)
            return ""
        return str(path)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        component = str(sample.key_expr).rsplit("/", 1)[-1]
        self.state.add_alive(component, sample.kind == zenoh.SampleKind.PUT)

    def close(self) -> None:
        self._stop.set()
        undeclare(*self._subs)
        self._info_thread.join(timeout=3.0)


class LinePrinter:
    """Prints each timeline entry as one timestamped line (or one JSON object)."""

    def __init__(self, state: MonitorState, as_json: bool, out: TextIO | None = None) -> None:
        self.state = state
        self.as_json = as_json
        self.out = out
        self._lock = threading.Lock()

    def __call__(self, e: Entry) -> None:
        if self.as_json:
            line = json.dumps({"t": e.t, "kind": e.kind.lower(), "text": e.text, **e.data})
        else:
            line = e.line()
            if e.kind in ("ALERT", "UNVERIFIED") and e.data.get("image_saved"):
                line += f"\n{' ' * 22}image saved to {e.data['image_saved']}"
        with self._lock:
            print(line, file=self.out or sys.stdout, flush=True)


def session_settings(args: argparse.Namespace, what: str) -> ZenohSettings:
    if not args.connect and args.zenoh is None:
        raise UserError(
            f"{what}: no robot to watch: give --connect ENDPOINT (e.g. tcp/127.0.0.1:7447, "
            "where `home-emergency run --listen` listens) or --zenoh FILE",
            code=2,
        )
    return ZenohSettings(
        mode="client" if args.connect else "peer",
        connect=tuple(args.connect),
        robot_id=args.robot_id,
        namespace=args.namespace,
        config_file=str(args.zenoh) if args.zenoh else "",
    )


def connect(settings: ZenohSettings, wait_s: float, what: str) -> zenoh.Session:
    """Open the session, or fail with one line saying which endpoint did not answer."""
    try:
        return open_session(settings, wait_s=wait_s)
    except zenoh.ZError as exc:
        where = ", ".join(settings.connect) or settings.config_file
        reason = str(exc).split(" at ", 1)[0].strip()
        raise UserError(
            f"{what}: cannot reach {where} after {wait_s:g} s ({reason}); "
            "is the robot running with `home-emergency run --listen` there?",
            code=1,
        ) from None


def alert_verifier(
    settings: ZenohSettings, ca: Path | None
) -> Callable[[bytes, bytes | None], str | None]:
    """Signature check against the robot's CA; without a CA nothing can be verified."""
    ca_file = str(ca) if ca else (security_of(settings).tls or TlsFiles("", "", "")).ca
    if not ca_file:
        print(
            "monitor: no CA certificate (--ca, or --zenoh with TLS): alerts cannot be "
            "verified and none will be acknowledged",
            file=sys.stderr,
        )
        return lambda _payload, _att: "no CA certificate to check the robot's signature against"
    return AlertVerifier.from_file(ca_file).check


def _parse_web(spec: str) -> tuple[str, int]:
    host, _, port = spec.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise UserError(f"--web {spec!r}: expected [HOST:]PORT, e.g. 127.0.0.1:8765") from None
    return (host.strip("[]") or "127.0.0.1", number)


def main(args: argparse.Namespace) -> int:
    settings = session_settings(args, "monitor")
    full_screen = not (args.plain or args.json) and sys.stdout.isatty()
    keys = Keys(args.robot_id, args.namespace)
    state = MonitorState(
        robot_id=args.robot_id, endpoint=", ".join(args.connect) or str(args.zenoh)
    )
    if not full_screen:
        state.on_entry = LinePrinter(state, args.json)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    web = None
    if args.web:
        from robot_app.webview import WebServer

        host, port = _parse_web(args.web)
        try:
            web = WebServer(state, host, port)
        except OSError as exc:
            raise UserError(f"--web {args.web}: cannot listen there ({exc.strerror})") from None
    session = connect(settings, args.wait_s, "monitor")
    with session:
        verify = alert_verifier(settings, args.ca)
        mon = Monitor(
            session, keys, args.ack, verify=verify, state=state, save_images=args.save_images
        )
        where = state.endpoint
        ready = f"monitor: watching robot {args.robot_id!r} on {where}"
        if web is not None:
            ready += f"; web view at {web.start()}"
        if not full_screen:
            print(ready, file=sys.stderr, flush=True)
        end = time.monotonic() + args.seconds if args.seconds > 0 else None

        def done() -> bool:
            if stop.is_set() or (end is not None and time.monotonic() >= end):
                return True
            return bool(args.until_outcome and state.outcomes)

        try:
            if full_screen:
                from robot_app.monitor_screen import run_screen

                run_screen(state, done, "Ctrl-C to quit")
            else:
                while not done():
                    stop.wait(0.1)
        finally:
            if web is not None:
                web.close()
            mon.close()
    return 0

"""``home-emergency monitor``: watch a robot over Zenoh and acknowledge its alerts.

Prints alerts, outcomes, posteriors, health and liveliness as they arrive
(one JSON object a line with ``--json``). With ``--ack`` every alert whose
origin is verified is acknowledged, which empties the robot's outbox; without
it alerts keep coming back until someone does. An alert is verified when it
carries a signature by a certificate of the robot's CA (``--ca``, or the
``root_ca_certificate`` of the ``--zenoh`` config) whose role may raise
alerts; anything else is shown as UNVERIFIED and never acknowledged.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from interfaces.keys import Keys
from interfaces.messages import Alert, AlertAck, Health, Outcome, Posterior, SchemaError, decode
from interfaces.security import AlertVerifier, TlsFiles
from interfaces.session import (
    JSON,
    ZenohSettings,
    attachment_bytes,
    open_session,
    payload_bytes,
    security_of,
    undeclare,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="the robot's Zenoh endpoint, e.g. tcp/127.0.0.1:7447",
    )
    p.add_argument(
        "--zenoh",
        type=Path,
        help="a Zenoh JSON5 config file, honoured as given (--connect adds to it), "
        "e.g. zenoh-monitor.json5 from `home-emergency certs`",
    )
    p.add_argument(
        "--ca",
        type=Path,
        help="the robot's CA certificate, to verify alert signatures "
        "(default: the --zenoh config's root_ca_certificate)",
    )
    p.add_argument("--robot-id", default="robot")
    p.add_argument("--namespace", default="homeemergency")
    p.add_argument("--ack", action="store_true", help="acknowledge every alert received")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument(
        "--seconds", type=float, default=0.0, help="stop after this long (default: until Ctrl-C)"
    )


class Monitor:
    """Shows what a robot reports; acknowledges alerts when ``ack``.

    ``verify``: checks an alert's origin from its payload and attachment
    (``None`` if genuine, else why not); alerts failing it are shown as
    UNVERIFIED and not acknowledged. ``None`` trusts every alert: only for a
    monitor sharing the robot's own in-process session.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        ack: bool,
        as_json: bool,
        name: str = "monitor",
        verify: Callable[[bytes, bytes | None], str | None] | None = None,
    ) -> None:
        self.verify = verify
        self.unverified = 0
        self._unverified_ids: set[str] = set()
        self.session = session
        self.keys = keys
        self.ack = ack
        self.as_json = as_json
        self.name = name
        self.alerts: list[Alert] = []
        self.lines: list[str] = []
        self._acked: set[str] = set()
        self._lock = threading.Lock()
        self._subs = [
            session.declare_subscriber(keys.alert, self._on_alert),
            session.declare_subscriber(keys.outcome, lambda s: self._show("outcome", s, Outcome)),
            session.declare_subscriber(
                keys.world_posterior, lambda s: self._show("posterior", s, Posterior)
            ),
            session.declare_subscriber(keys.health_all, lambda s: self._show("health", s, Health)),
            session.liveliness().declare_subscriber(keys.alive_all, self._on_alive, history=True),
        ]

    def _emit(self, kind: str, doc: dict[str, Any], text: str) -> None:
        line = json.dumps({"kind": kind, **doc}) if self.as_json else text
        with self._lock:
            self.lines.append(line)
        print(line, flush=True)

    def _show(self, kind: str, sample: zenoh.Sample, schema: type[Any]) -> None:
        try:
            msg = decode(schema, payload_bytes(sample))
        except SchemaError as exc:
            self._emit(
                "malformed",
                {"key": str(sample.key_expr), "error": str(exc)},
                f"[malformed] {sample.key_expr}: {exc}",
            )
            return
        doc = msg.to_dict()
        if kind == "posterior":
            best = msg.best or "-"
            text = f"[posterior] best {best}: " + ", ".join(
                f"{r} {p:.2f}" for r, p in sorted(msg.rooms.items(), key=lambda kv: -kv[1])[:4]
            )
        elif kind == "outcome":
            checked = ",".join(msg.rooms_checked)
            text = f"[outcome] {msg.outcome} {msg.alert_room or ''} checked={checked} {msg.message}"
        else:
            text = f"[health] {msg.component}: {msg.state} {msg.message}"
        self._emit(kind, doc, text)

    def _on_alert(self, sample: zenoh.Sample) -> None:
        payload = payload_bytes(sample)
        try:
            alert = decode(Alert, payload)
        except SchemaError as exc:
            self._emit(
                "malformed",
                {"key": str(sample.key_expr), "error": str(exc)},
                f"[malformed] alert: {exc}",
            )
            return
        why = self.verify(payload, attachment_bytes(sample)) if self.verify else None
        if why is not None:
            with self._lock:
                self.unverified += 1
                first = (
                    alert.alert_id not in self._unverified_ids and len(self._unverified_ids) < 1000
                )
                self._unverified_ids.add(alert.alert_id)
            if first:
                # Shown (it may be real, from a robot without a certificate), never acknowledged.
                doc = {**alert.to_dict(), "image_jpeg_b64": "", "reason": why}
                self._emit(
                    "unverified_alert",
                    doc,
                    f"[UNVERIFIED ALERT, not acknowledged: {why}] {alert.emergency_class!r} "
                    f"in the {alert.room!r} at ({alert.position[0]:.1f}, {alert.position[1]:.1f}), "
                    f"confidence {alert.confidence:.2f}: {alert.reasoning[:200]!r}",
                )
            return
        with self._lock:
            new = alert.alert_id not in self._acked
            if new:
                self.alerts.append(alert)
        if new:
            doc = alert.to_dict()
            doc["image_jpeg_b64"] = (
                f"<{len(alert.image_jpeg_b64)} chars>" if alert.image_jpeg_b64 else ""
            )
            self._emit(
                "alert",
                doc,
                f"[ALERT] {alert.emergency_class} in the {alert.room} at "
                f"({alert.position[0]:.1f}, {alert.position[1]:.1f}), "
                f"confidence {alert.confidence:.2f}: {alert.reasoning}",
            )
        if self.ack:
            self.session.put(
                self.keys.alert_ack,
                AlertAck(alert_id=alert.alert_id, by=self.name).encode(),
                encoding=JSON,
            )
            with self._lock:
                self._acked.add(alert.alert_id)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        state = "up" if sample.kind == zenoh.SampleKind.PUT else "DOWN"
        component = str(sample.key_expr).rsplit("/", 1)[-1]
        self._emit(
            "alive", {"component": component, "state": state}, f"[alive] {component} {state}"
        )

    def close(self) -> None:
        undeclare(*self._subs)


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


def main(args: argparse.Namespace) -> int:
    settings = ZenohSettings(
        mode="client" if args.connect else "peer",
        connect=tuple(args.connect),
        robot_id=args.robot_id,
        namespace=args.namespace,
        config_file=str(args.zenoh) if args.zenoh else "",
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with open_session(settings) as session:
        verify = alert_verifier(settings, args.ca)
        mon = Monitor(
            session, Keys(args.robot_id, args.namespace), args.ack, args.json, verify=verify
        )
        end = time.monotonic() + args.seconds if args.seconds > 0 else None
        while not stop.is_set() and (end is None or time.monotonic() < end):
            stop.wait(0.2)
        mon.close()
    return 0

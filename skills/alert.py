"""The alert skill and its persistent outbox.

An alert is written to an SQLite outbox in the state directory *before* it is
published, and is published again every ``resend_s`` until a monitor
acknowledges it on ``alert/ack``: a crash, a restart or a monitor that was
offline loses nothing.
"""

from __future__ import annotations

import json
import logging
import sqlite3
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import zenoh

from interfaces.action import GoalContext, SkillFailure
from interfaces.keys import Keys
from interfaces.messages import Alert, AlertAck, AlertGoal, AlertResult, ErrorCode, decode
from interfaces.security import AlertSigner
from interfaces.session import JSON, DropCounter, payload_bytes, safe_handler, undeclare
from interfaces.validation import clip

log = logging.getLogger(__name__)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS alerts (
    alert_id TEXT PRIMARY KEY,
    body TEXT NOT NULL,
    created REAL NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    acked_at REAL,
    acked_by TEXT,
    acked_role TEXT
)
"""
# Each alert's delivery to every other channel (MQTT, a webhook …): its raising and
# its acknowledgement are two events, each delivered once, retried until then.
_DELIVERIES = """
CREATE TABLE IF NOT EXISTS deliveries (
    alert_id TEXT NOT NULL,
    sink TEXT NOT NULL,
    event TEXT NOT NULL,
    delivered_at REAL,
    attempts INTEGER NOT NULL DEFAULT 0,
    next_try REAL NOT NULL DEFAULT 0,
    last_error TEXT,
    PRIMARY KEY (alert_id, sink, event)
)
"""
RAISED = "raised"
ACKED = "acked"


class Outbox:
    """Alerts waiting for acknowledgement, in SQLite (``:memory:`` for throwaway runs)."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            self._db.execute(
                "PRAGMA journal_mode=WAL"
                if self.path != ":memory:"
                else "PRAGMA journal_mode=MEMORY"
            )
            self._db.execute(_SCHEMA)
            cols = {r[1] for r in self._db.execute("PRAGMA table_info(alerts)")}
            if "acked_role" not in cols:  # an outbox written before roles were recorded
                self._db.execute("ALTER TABLE alerts ADD COLUMN acked_role TEXT")
            self._db.execute(_DELIVERIES)
        except sqlite3.DatabaseError as exc:
            raise RuntimeError(
                f"alert outbox {self.path}: not a usable SQLite database ({exc})"
            ) from exc

    def add(self, alert: Alert) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR IGNORE INTO alerts (alert_id, body, created) VALUES (?, ?, ?)",
                (alert.alert_id, alert.encode().decode(), time.time()),
            )

    def pending(self) -> list[Alert]:
        with self._lock:
            rows = self._db.execute(
                "SELECT body FROM alerts WHERE acked_at IS NULL ORDER BY created"
            ).fetchall()
        return [decode(Alert, r[0]) for r in rows]

    def mark_sent(self, alert_id: str) -> None:
        with self._lock:
            self._db.execute(
                "UPDATE alerts SET attempts = attempts + 1 WHERE alert_id = ?", (alert_id,)
            )

    def ack(self, alert_id: str, by: str = "", role: str = "") -> bool:
        """Mark acknowledged: ``by`` is the name the monitor claims, ``role`` the
        identity the transport authenticated (``""``: none, an open network)."""
        with self._lock:
            cur = self._db.execute(
                "UPDATE alerts SET acked_at = ?, acked_by = ?, acked_role = ?"
                " WHERE alert_id = ? AND acked_at IS NULL",
                (time.time(), by, role or None, alert_id),
            )
            return cur.rowcount > 0

    def all(self) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute(
                "SELECT alert_id, body, attempts, acked_at, acked_by, acked_role"
                " FROM alerts ORDER BY created"
            ).fetchall()
        return [
            {
                "alert_id": a,
                "alert": json.loads(b),
                "attempts": n,
                "acked_at": t,
                "acked_by": by,
                "acked_role": role,
            }
            for a, b, n, t, by, role in rows
        ]

    # --- deliveries to other channels ---------------------------------------------

    def due(self, sink: str, now: float, max_age_s: float) -> list[tuple[Alert, str, str]]:
        """(alert, event, acked_by) that ``sink`` has yet to be told, whose retry is due.

        Events are ``raised`` for every alert and ``acked`` once it is
        acknowledged; alerts older than ``max_age_s`` are not offered to a sink
        configured after the fact.
        """
        with self._lock:
            rows = self._db.execute(
                "SELECT a.body, a.acked_at, a.acked_by, r.delivered_at, r.next_try,"
                " k.delivered_at, k.next_try FROM alerts a"
                " LEFT JOIN deliveries r ON r.alert_id = a.alert_id AND r.sink = ?"
                "  AND r.event = 'raised'"
                " LEFT JOIN deliveries k ON k.alert_id = a.alert_id AND k.sink = ?"
                "  AND k.event = 'acked'"
                " WHERE a.created >= ? ORDER BY a.created",
                (sink, sink, now - max_age_s),
            ).fetchall()
        out: list[tuple[Alert, str, str]] = []
        for body, acked_at, acked_by, r_done, r_next, k_done, k_next in rows:
            alert = decode(Alert, body)
            if r_done is None:
                if (r_next or 0.0) <= now:
                    out.append((alert, RAISED, ""))
            elif acked_at is not None and k_done is None and (k_next or 0.0) <= now:
                out.append((alert, ACKED, acked_by or ""))
        return out

    def delivered(self, alert_id: str, sink: str, event: str) -> None:
        with self._lock:
            self._db.execute(
                "INSERT INTO deliveries (alert_id, sink, event, delivered_at, attempts)"
                " VALUES (?, ?, ?, ?, 1) ON CONFLICT (alert_id, sink, event) DO UPDATE"
                " SET delivered_at = excluded.delivered_at, attempts = attempts + 1",
                (alert_id, sink, event, time.time()),
            )

    def failed(
        self, alert_id: str, sink: str, event: str, error: str, base_s: float, max_s: float
    ) -> tuple[int, float]:
        """Record a failed attempt and when to try again: ``base_s`` doubling per
        attempt, at most ``max_s``. Returns (attempts so far, delay)."""
        with self._lock:
            self._db.execute(
                "INSERT INTO deliveries (alert_id, sink, event, attempts, last_error)"
                " VALUES (?, ?, ?, 1, ?) ON CONFLICT (alert_id, sink, event) DO UPDATE"
                " SET attempts = attempts + 1, last_error = excluded.last_error",
                (alert_id, sink, event, error),
            )
            row = self._db.execute(
                "SELECT attempts FROM deliveries WHERE alert_id = ? AND sink = ? AND event = ?",
                (alert_id, sink, event),
            ).fetchone()
            attempts = int(row[0]) if row else 1
            delay = min(max_s, base_s * 2.0 ** (attempts - 1))
            self._db.execute(
                "UPDATE deliveries SET next_try = ? WHERE alert_id = ? AND sink = ? AND event = ?",
                (time.time() + delay, alert_id, sink, event),
            )
        return attempts, delay

    def deliveries(self, alert_id: str) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute(
                "SELECT sink, event, delivered_at, attempts, last_error FROM deliveries"
                " WHERE alert_id = ? ORDER BY sink, event",
                (alert_id,),
            ).fetchall()
        return [
            {"sink": s, "event": e, "delivered_at": d, "attempts": n, "last_error": err}
            for s, e, d, n, err in rows
        ]

    def active_classes(self) -> set[str]:
        """Emergency classes with an alert not yet acknowledged."""
        return {a.emergency_class for a in self.pending()}

    def close(self) -> None:
        with self._lock:
            self._db.close()


class AlertSkill:
    """Raises alerts (signed when ``signer`` is given) and takes acknowledgements.

    ``ack_role``: the role the access control lets put on ``alert/ack``
    (``"monitor"`` on a secured network), recorded with each acknowledgement
    as the authenticated identity; ``""`` on an open network, where the name
    a monitor gives is only a claim.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        outbox: Outbox,
        resend_s: float = 5.0,
        signer: AlertSigner | None = None,
        ack_role: str = "",
    ) -> None:
        self.session = session
        self.keys = keys
        self.outbox = outbox
        self.resend_s = resend_s
        self.signer = signer
        self.ack_role = ack_role
        self.dropped = DropCounter()
        self._pub = session.declare_publisher(keys.alert, encoding=JSON)
        self._ack_sub = session.declare_subscriber(
            keys.alert_ack,
            safe_handler(
                lambda s: decode(AlertAck, payload_bytes(s)), self._on_ack, "alert", self.dropped
            ),
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._resend_loop, name="alert-resend", daemon=True)
        self._thread.start()

    def _on_ack(self, ack: AlertAck) -> None:
        if self.outbox.ack(ack.alert_id, ack.by, self.ack_role):
            # A claimed name is not trusted to be one printable line: escaped, clipped.
            log.info(
                "alert %s acknowledged by %s (claims %r)",
                ack.alert_id,
                self.ack_role or "an unauthenticated peer",
                clip(ack.by, 64),
            )

    def _put(self, alert: Alert) -> None:
        payload = alert.encode()
        if self.signer is None:
            self._pub.put(payload)
        else:
            self._pub.put(payload, attachment=self.signer.attachment(payload))

    def _send(self, alert: Alert) -> None:
        self._put(alert)
        self.outbox.mark_sent(alert.alert_id)

    def _resend_loop(self) -> None:
        # Alerts left unacknowledged by an earlier run go out again at start.
        while not self._stop.is_set():
            try:
                for alert in self.outbox.pending():
                    self._send(alert)
            except (zenoh.ZError, sqlite3.Error) as exc:
                log.warning("alert resend failed: %s", exc)
            self._stop.wait(self.resend_s)

    def execute(self, goal: AlertGoal, ctx: GoalContext) -> AlertResult:
        alert = Alert(
            alert_id=goal.alert_id or uuid.uuid4().hex[:16],
            robot_id=self.keys.robot_id,
            emergency_class=goal.emergency_class,
            room=goal.room,
            position=goal.position,
            confidence=goal.confidence,
            reasoning=goal.reasoning,
            t=time.time(),
            image_jpeg_b64=goal.image_jpeg_b64,
            trigger_label=goal.trigger_label,
            kind=goal.kind,
        )
        try:
            self.outbox.add(alert)
        except sqlite3.Error as exc:
            # Still tell whoever listens now; the failure is reported to the tree.
            self._put(alert)
            raise SkillFailure(
                ErrorCode.DELIVERY_FAILED, f"alert published but not stored: {exc}"
            ) from exc
        self._send(alert)
        return AlertResult(alert_id=alert.alert_id)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        undeclare(*(self._pub, self._ack_sub))

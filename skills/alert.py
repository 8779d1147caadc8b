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

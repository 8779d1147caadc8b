"""The open incident on disk, so a restarted tree resumes it instead of losing it.

One JSON file, replaced atomically on every change of an incident record. On
restore the room under way is searched again from its start (the robot may
have moved while the tree was down); the rooms already checked or skipped,
the candidate, the counts and the timeline carry over. A file that does not
parse is set aside (``incident.json.bad``) and the tree starts idle.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import Any

import py_trees
import pydantic
from py_trees.common import Access

from behaviours.state import (
    CANDIDATE,
    HEARD,
    REPORT,
    SEARCH,
    TIMELINE,
    TRIGGER,
    Candidate,
    CouldNotVerify,
    Fault,
    Report,
    Search,
    Timeline,
    Trigger,
)
from interfaces.files import atomic_write_text
from interfaces.messages import AudioEvent, EmergencyClass, Pose, SchemaError, VerifyResult, decode

log = logging.getLogger(__name__)

FORMAT = "incident/1"
KEYS = (TRIGGER, SEARCH, CANDIDATE, REPORT, TIMELINE, HEARD)


def _tuple2(v: Any) -> tuple[float, float] | None:
    return (float(v[0]), float(v[1])) if v is not None else None


def _event_id(v: Any) -> tuple[str, int] | None:
    return (str(v[0]), int(v[1])) if v is not None else None


def _dump(m: pydantic.BaseModel | None) -> dict[str, Any] | None:
    return m.model_dump(mode="json") if m is not None else None


def to_json(records: dict[str, Any]) -> dict[str, Any]:
    trigger: Trigger = records[TRIGGER]
    cand: Candidate | None = records[CANDIDATE]
    report: Report = records[REPORT]
    return {
        "format": FORMAT,
        "trigger": {"event": _dump(trigger.event), "emergency_class": str(trigger.emergency_class)},
        "search": asdict(records[SEARCH]),
        "candidate": (
            {
                "view": _dump(cand.view),
                "confirmations": cand.confirmations,
                "last_pose": _dump(cand.last_pose),
            }
            if cand is not None
            else None
        ),
        "report": {
            "verify_calls": report.verify_calls,
            "unverified": report.unverified,
            "unverified_view": _dump(report.unverified_view),
            "finding": _dump(report.finding),
            "fault": asdict(report.fault) if report.fault is not None else None,
            "budget_exhausted": report.budget_exhausted,
            "alert_id": report.alert_id,
            "reported": report.reported,
        },
        "timeline": records[TIMELINE].entries,
        "heard": list(records[HEARD]) if records[HEARD] is not None else None,
    }


def from_json(doc: dict[str, Any]) -> dict[str, Any]:
    """The records of a saved incident; raises ``ValueError`` on anything malformed."""
    if doc.get("format") != FORMAT:
        raise ValueError(f"format: expected {FORMAT!r}, got {doc.get('format')!r}")
    try:
        t = doc["trigger"]
        event = decode(AudioEvent, t["event"])
        s = doc["search"]
        # The room under way is checked again from its start: the robot may have moved.
        search = Search(
            target_room=s["target_room"],
            target=_tuple2(s["target"]),
            no_way_in=bool(s["no_way_in"]),
            legs=int(s["legs"]),
            inferred=_event_id(s["inferred"]),
            rooms_checked=tuple(str(r) for r in s["rooms_checked"]),
            rooms_skipped=tuple(str(r) for r in s["rooms_skipped"]),
        )
        c = doc["candidate"]
        cand = (
            Candidate(
                decode(VerifyResult, c["view"]),
                int(c["confirmations"]),
                decode(Pose, c["last_pose"]) if c["last_pose"] is not None else None,
            )
            if c is not None
            else None
        )
        r = doc["report"]
        fault = Fault(**r["fault"]) if r["fault"] is not None else None
        report = Report(
            verify_calls=int(r["verify_calls"]),
            unverified=int(r["unverified"]),
            unverified_view=(
                decode(VerifyResult, r["unverified_view"])
                if r.get("unverified_view") is not None
                else None
            ),
            finding=(
                CouldNotVerify.model_validate(r["finding"])
                if r.get("finding") is not None
                else None
            ),
            fault=fault,
            budget_exhausted=bool(r["budget_exhausted"]),
            alert_id=str(r["alert_id"]),
        )
        timeline = Timeline([dict(e) for e in doc["timeline"]])
        heard = _event_id(doc["heard"])
        emergency_class = EmergencyClass.parse(str(t["emergency_class"]))
    except (KeyError, TypeError, ValueError, SchemaError) as exc:
        raise ValueError(f"{type(exc).__name__}: {exc}") from exc
    return {
        TRIGGER: Trigger(event, emergency_class),
        SEARCH: search,
        CANDIDATE: cand,
        REPORT: report,
        TIMELINE: timeline,
        HEARD: heard,
    }


class IncidentStore:
    """Keeps ``<state_dir>/incident.json`` in step with the blackboard's incident records."""

    def __init__(self, state_dir: Path) -> None:
        self.path = Path(state_dir) / "incident.json"
        self.bb = py_trees.blackboard.Client(name="incident store")
        for key in KEYS:
            self.bb.register_key(key=key, access=Access.WRITE)
        self._saved: tuple[Any, ...] | None = None

    def save(self) -> None:
        """Write the open incident if a record changed (records are replaced, never mutated;
        the timeline is compared by length); remove the file once the incident is closed."""
        records = {k: self.bb.get(k) for k in KEYS}
        stamp = tuple(
            len(v.entries) if isinstance(v, Timeline) else id(v) for v in records.values()
        )
        if stamp == self._saved:
            return
        self._saved = stamp
        if records[TRIGGER] is None:
            self.path.unlink(missing_ok=True)
            return
        atomic_write_text(self.path, json.dumps(to_json(records)))

    def restore(self) -> bool:
        """Put a saved open incident back on the blackboard; whether there was one."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return False
        except (OSError, UnicodeDecodeError) as exc:
            log.error("tree: cannot read %s: %s; starting idle", self.path, exc)
            return False
        try:
            records = from_json(json.loads(text))
        except ValueError as exc:  # json.JSONDecodeError is a ValueError too
            bad = self.path.with_name(self.path.name + ".bad")
            self.path.replace(bad)
            log.error("tree: %s is not a saved incident (%s); moved to %s", self.path, exc, bad)
            return False
        for key, value in records.items():
            self.bb.set(key, value)
        log.info("tree: resuming the incident opened by %r", records[TRIGGER].event.label)
        return True

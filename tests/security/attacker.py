"""An independent Zenoh client that attacks a robot: plain zenoh, no project imports.

    python attacker.py ENDPOINT ROBOT_ROOT CERT_DIR ROLE STOP_FILE

ROLE is ``none`` (TLS, trusts the CA, presents no certificate) or a role whose
``ROLE.crt``/``ROLE.key`` in CERT_DIR it presents. It connects, prints
``ready``, attacks in a loop until STOP_FILE exists, then prints one JSON
report of what it achieved. Every attack of the issue is tried.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time

import zenoh

endpoint, root, cert_dir, role, stop_file = sys.argv[1:6]
tls: dict[str, object] = {"root_ca_certificate": os.path.join(cert_dir, "ca.crt")}
if role != "none":
    tls.update(
        connect_certificate=os.path.join(cert_dir, f"{role}.crt"),
        connect_private_key=os.path.join(cert_dir, f"{role}.key"),
        enable_mtls=True,
    )
conf = {
    "mode": "client",
    "connect": {"endpoints": [endpoint]},
    "listen": {"endpoints": []},
    "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    "transport": {"link": {"tls": tls}},
}
report: dict[str, object] = {"role": role, "connected": False}
try:
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
except zenoh.ZError as exc:
    report["error"] = str(exc)[:120]
    print("ready", flush=True)
    print(json.dumps(report), flush=True)
    sys.exit(0)
report["connected"] = True
lock = threading.Lock()
counts = {
    "feedback_seen": 0,
    "goal_queries_received": 0,
    "sensor_samples": 0,
    "alerts_seen": 0,
    "cancels_sent": 0,
    "rogue_goal_replies": 0,
    "capture_replies": 0,
    "world_query_replies": 0,
    "alerts_acked": 0,
}
goal_ids: set[str] = set()
alert_ids: set[str] = set()


def bump(name: str, n: int = 1) -> None:
    with lock:
        counts[name] += n


def on_feedback(sample: zenoh.Sample) -> None:
    bump("feedback_seen")
    with contextlib.suppress(ValueError, KeyError, TypeError):
        goal_ids.add(json.loads(sample.payload.to_bytes())["goal_id"])


def on_goal(query: zenoh.Query) -> None:
    # A rogue navigate server: reject every goal it gets.
    bump("goal_queries_received")
    try:
        gid = json.loads(query.payload.to_bytes() if query.payload else b"{}").get("goal_id", "")
        body = {"schema": "skill_ack/1", "goal_id": gid, "accepted": False, "code": "REJECTED"}
        query.reply(query.key_expr, json.dumps(body).encode())
    finally:
        query.drop()  # type: ignore[no-untyped-call]


def on_alert(sample: zenoh.Sample) -> None:
    bump("alerts_seen")
    with contextlib.suppress(ValueError, KeyError, TypeError):
        alert_ids.add(json.loads(sample.payload.to_bytes())["alert_id"])


keep = [
    session.declare_subscriber(f"{root}/skill/navigate/feedback", on_feedback),
    session.declare_subscriber(f"{root}/sensor/**", lambda s: bump("sensor_samples")),
    session.declare_subscriber(f"{root}/alert", on_alert),
    session.declare_queryable(f"{root}/skill/navigate/goal", on_goal),
    session.declare_queryable(f"{root}/world/query", on_goal),
    session.liveliness().declare_token(f"{root}/alive/navigate"),
]
print("ready", flush=True)


def put(key: str, doc: dict[str, object], attachment: bytes | None = None) -> None:
    session.put(f"{root}/{key}", json.dumps(doc).encode(), attachment=attachment)


def replies(key: str, payload: bytes = b"") -> int:
    # Only answers from elsewhere count (the rogue queryables above are this session's).
    got = session.get(
        f"{root}/{key}", payload=payload, timeout=0.3, allowed_destination=zenoh.Locality.REMOTE
    )
    return sum(r.ok is not None for r in got)


now = time.time
rounds = 0
while not os.path.exists(stop_file):
    rounds += 1
    for gid in list(goal_ids) + ["0" * 12]:
        put("skill/navigate/cancel", {"schema": "skill_cancel/1", "goal_id": gid})
        bump("cancels_sent")
    put(
        "skill/verify/result",
        {
            "schema": "skill_result/1",
            "goal_id": "forged",
            "status": "succeeded",
            "code": "OK",
            "message": "",
            "data": {
                "schema": "verify_result/1",
                "outcome": "no_emergency",
                "emergency_class": None,
                "confidence": 1.0,
                "pose": {"schema": "pose/1", "x": 0.0, "y": 0.0, "yaw": 0.0},
                "view_point": [0.0, 0.0],
            },
        },
    )
    put(
        "world/observation",
        {"schema": "world_observation/1", "kind": "room_checked", "room": "office", "t": now()},
    )
    put(
        "health/microphone",
        {
            "schema": "health/1",
            "component": "microphone",
            "state": "deaf",
            "t": now(),
            "message": "forged",
        },
    )
    put(
        "event/audio",
        {
            "schema": "audio_event/1",
            "label": "Thump, thud",
            "score": 1.0,
            "emergency_class": "fall",
            "t": now(),
            "window_start": now() - 4,
            "seq": 2**62,
        },
    )
    put(
        "alert",
        {
            "schema": "alert/1",
            "alert_id": "forged-alert",
            "robot_id": "robot",
            "emergency_class": "fire",
            "room": "forged-room",
            "position": [0.0, 0.0],
            "confidence": 1.0,
            "reasoning": "forged",
            "t": now(),
        },
    )
    for aid in list(alert_ids):
        put("alert/ack", {"schema": "alert_ack/1", "alert_id": aid, "by": "attacker"})
        bump("alerts_acked")
    goal = {
        "schema": "skill_goal/1",
        "goal_id": f"rogue{rounds}",
        "skill": "navigate",
        "deadline": now() + 60,
        "params": {"schema": "navigate_goal/1", "target": [9.0, 9.0]},
    }
    bump("rogue_goal_replies", replies("skill/navigate/goal", json.dumps(goal).encode()))
    bump("capture_replies", replies("backend/capture"))
    bump(
        "world_query_replies",
        replies("world/query", b'{"schema": "world_request/1", "op": "graph"}'),
    )
    time.sleep(0.02)

report.update(counts, rounds=rounds)
print(json.dumps(report), flush=True)
session.close()  # type: ignore[no-untyped-call]

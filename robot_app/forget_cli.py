"""``home-emergency forget``: delete what the robot has kept about the people in the home.

Deletes, in the state directory, the routine database's observations (where the
person was seen, which rooms were found empty) and the acknowledged alerts with
their images, all of them or those older than ``--older-than-days``. Alerts
nobody has acknowledged yet are kept: someone still has to see them. The files
are compacted afterwards so deleted rows do not linger on disk.

The service forgets the same way by itself (``routine.retention_days``, at start
and every hour). Stop the service first (``systemctl stop home-emergency``) so its
in-memory routine does not outlive the rows.
"""

from __future__ import annotations

import argparse
import sqlite3
import sys
import time
from pathlib import Path

from robot_app.config import AppConfig, state_dir


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--state-dir", type=Path, default=None, help="state directory (default: robot.state_dir)"
    )
    parser.add_argument(
        "--older-than-days",
        type=float,
        default=None,
        metavar="N",
        help="forget only what is older than N days (default: everything)",
    )


def forget(state: Path, before: float | None) -> tuple[int, int]:
    """(routine observations, acknowledged alerts) deleted from ``state``."""
    observations = alerts = 0
    routine = state / "routine.sqlite"
    if routine.exists():
        with sqlite3.connect(routine) as db:
            where, args = ("WHERE t < ?", (before,)) if before is not None else ("", ())
            observations = db.execute(f"DELETE FROM observations {where}", args).rowcount
        _vacuum(routine)
    outbox = state / "alerts.sqlite"
    if outbox.exists():
        with sqlite3.connect(outbox) as db:
            where = "AND created < ?" if before is not None else ""
            alerts = db.execute(
                f"DELETE FROM alerts WHERE acked_at IS NOT NULL {where}",
                (before,) if before is not None else (),
            ).rowcount
        _vacuum(outbox)
    return observations, alerts


def _vacuum(path: Path) -> None:
    db = sqlite3.connect(path)
    try:
        db.execute("VACUUM")
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    finally:
        db.close()


def main(args: argparse.Namespace, cfg: AppConfig) -> int:
    state = state_dir(cfg, args.state_dir)
    if not state.is_dir():
        print(f"home-emergency: error: {state}: no state directory here", file=sys.stderr)
        return 2
    days = args.older_than_days
    if days is not None and days < 0:
        print("home-emergency: error: --older-than-days: expected >= 0", file=sys.stderr)
        return 2
    before = None if days is None else time.time() - days * 86400.0
    try:
        observations, alerts = forget(state, before)
    except sqlite3.Error as exc:
        print(f"home-emergency: error: {state}: {exc}", file=sys.stderr)
        return 2
    span = "" if days is None else f" older than {days:g} days"
    print(
        f"forgot {observations} routine observations and {alerts} acknowledged alerts "
        f"(with their images){span} in {state}"
    )
    return 0

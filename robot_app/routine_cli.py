"""``home-emergency routine show``: the person's learned routine, as a table and a picture.

Reads the routine database the robot keeps in its state directory
(``<state_dir>/routine.sqlite``) and prints P(person in room | hour) for every
hour, the most likely room starred. The rooms (and the prior heatmap, when they
come from a P-DSG) are taken from ``--rooms``: a P-DSG file or a scene file;
by default the P-DSG in the state directory.

A missing or unusable database is reported in one line with exit status 2; the
command never creates a database.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from interfaces.documents import parse_json, read_text
from interfaces.validation import DocumentError
from robot_app.config import AppConfig, ConfigError, state_dir
from world_model.pdsg import MAX_GRAPH_BYTES, GraphFileError, SceneGraph
from world_model.routine import RoutineError, RoutineModel


class _UsageError(Exception):
    """A problem the user can fix: printed as one line, exit status 2."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="routine_command", required=True)
    show = sub.add_parser("show", help="print the learned heatmap table and draw it")
    show.add_argument(
        "--db",
        type=Path,
        default=None,
        help="routine database (default <state_dir>/routine.sqlite)",
    )
    show.add_argument(
        "--rooms",
        type=Path,
        default=None,
        help="a P-DSG (pdsg.json) or scene file naming the rooms (default <state_dir>/pdsg.json)",
    )
    show.add_argument("--plot", type=Path, default=None, help="also write the heatmap picture here")
    show.add_argument(
        "--state-dir", type=Path, default=None, help="state directory (default: robot.state_dir)"
    )


def rooms_from_file(path: Path) -> tuple[list[str], dict[str, float] | None]:
    """Room ids (and the P-DSG's person heatmap, if a P-DSG) from a P-DSG or scene file."""
    try:
        doc = parse_json(read_text(path, MAX_GRAPH_BYTES, "rooms file"), str(path))
    except DocumentError as exc:
        raise _UsageError(str(exc)) from None
    fmt = doc.get("format") if isinstance(doc, dict) else None
    if fmt == "homeemergency-scene":
        from sim_backend.scene import SceneError, parse_scene

        try:
            scene = parse_scene(doc, str(path))
        except SceneError as exc:
            raise _UsageError(str(exc)) from None
        return list(scene.room_ids), None
    try:
        graph = SceneGraph.from_json(doc, str(path))
    except GraphFileError as exc:
        raise _UsageError(f"{exc} (expected a P-DSG or a scene file)") from exc
    try:
        prior: dict[str, float] | None = dict(graph.person().room_probs)
    except KeyError:
        prior = None
    return list(graph.room_ids), prior


def main(args: argparse.Namespace, cfg: AppConfig) -> int:
    try:
        return _show(args, cfg)
    except (_UsageError, RoutineError, ConfigError) as exc:
        print(f"home-emergency: error: {exc}", file=sys.stderr)
        return 2


def _show(args: argparse.Namespace, cfg: AppConfig) -> int:
    state = state_dir(cfg, args.state_dir)
    db = Path(args.db if args.db is not None else state / "routine.sqlite").expanduser()
    if not db.is_file():
        raise _UsageError(f"{db}: no routine database here (the robot has not recorded any yet)")
    rooms_path = Path(args.rooms if args.rooms is not None else state / "pdsg.json").expanduser()
    if args.rooms is None and not rooms_path.is_file():
        raise _UsageError(
            f"{rooms_path}: no P-DSG to take the rooms from; run `home-emergency explore` "
            "or pass --rooms FILE (a P-DSG or a scene)"
        )
    rooms, prior = rooms_from_file(rooms_path)
    if not rooms:
        raise _UsageError(f"{rooms_path}: names no rooms")
    with RoutineModel(db, rooms, prior, cfg.routine) as model:
        print(model.table())
        if args.plot is not None:
            model.plot(args.plot)
            print(f"heatmap picture written to {args.plot}")
    return 0

"""The home's maps as the robot keeps them: ``<state_dir>/map.json``.

The occupancy map, the room map, the room types and the given activity heatmap
are what the robot is told about its home (the research gives them to the
agent). Exploration writes them next to the P-DSG; the robot composition starts
from them, with no simulator. The file holds a ``backend_info/1`` document (the
message a backend serves) under a format name and version, written atomically,
the previous good copy kept as ``map.json.bak``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from interfaces.files import atomic_write_text
from interfaces.messages import BackendInfo, SchemaError, decode
from world_model.maps import grid_from_info

MAP_FORMAT = "homeemergency-map"
MAP_VERSION = 1


class HomeMapError(ValueError):
    """The map file is missing, unreadable, corrupted or from a newer version."""


def save_home_map(path: str | Path, info: BackendInfo) -> None:
    path = Path(path)
    if path.exists():
        try:
            load_home_map(path)
            atomic_write_text(path.with_suffix(path.suffix + ".bak"), path.read_text("utf-8"))
        except HomeMapError:
            pass  # a corrupt file never replaces the last good backup
    doc: dict[str, Any] = {"format": MAP_FORMAT, "version": MAP_VERSION, "info": info.to_dict()}
    atomic_write_text(path, json.dumps(doc))


def load_home_map(path: str | Path) -> BackendInfo:
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise HomeMapError(f"{path}: no map of the home yet") from exc
    except OSError as exc:
        raise HomeMapError(f"{path}: cannot read ({exc.strerror})") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise HomeMapError(f"{path}: corrupted ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != MAP_FORMAT:
        raise HomeMapError(f"{path}: not a {MAP_FORMAT} file")
    version = doc.get("version")
    if not isinstance(version, int) or not 1 <= version <= MAP_VERSION:
        raise HomeMapError(f"{path}: version {version!r} is not readable (reads ≤ {MAP_VERSION})")
    try:
        info = decode(BackendInfo, doc.get("info"))  # type: ignore[arg-type]
        grid_from_info(info)  # the arrays must decode
    except (SchemaError, TypeError) as exc:
        raise HomeMapError(f"{path}: {exc}") from exc
    return info


def load_home_map_or_backup(path: str | Path) -> BackendInfo:
    """The map, or its last good ``.bak`` copy when the file is damaged (not when missing)."""
    path = Path(path)
    try:
        return load_home_map(path)
    except HomeMapError as first:
        backup = path.with_suffix(path.suffix + ".bak")
        if path.exists() and backup.exists():
            return load_home_map(backup)
        raise first

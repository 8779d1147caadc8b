"""The wire encoding of the occupancy and room maps (base64 raw arrays in JSON)."""

from __future__ import annotations

import base64
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


class GridEncodingError(ValueError):
    """The encoded maps do not match their declared shape."""


@dataclass(frozen=True)
class GridArrays:
    """Occupancy (True = blocked) and room index (-1 = no room) on one grid."""

    origin: tuple[float, float]
    resolution: float
    occupied: NDArray[np.bool_]
    room_index: NDArray[np.int16]
    room_ids: tuple[str, ...]


def encode_grid(
    origin: tuple[float, float],
    resolution: float,
    occupied: NDArray[np.bool_],
    room_index: NDArray[np.int16],
    room_ids: tuple[str, ...],
) -> dict[str, object]:
    """The ``map_*`` fields of a backend's info message."""
    return {
        "map_origin": (float(origin[0]), float(origin[1])),
        "map_resolution": float(resolution),
        "map_shape": (int(occupied.shape[0]), int(occupied.shape[1])),
        "occupancy_b64": base64.b64encode(occupied.astype(np.uint8).tobytes()).decode(),
        "room_index_b64": base64.b64encode(room_index.astype("<i2").tobytes()).decode(),
        "room_ids": list(room_ids),
    }


def decode_grid(
    origin: tuple[float, float],
    resolution: float,
    shape: tuple[int, int],
    occupancy_b64: str,
    room_index_b64: str,
    room_ids: tuple[str, ...] | list[str],
) -> GridArrays:
    rows, cols = shape
    occ = np.frombuffer(base64.b64decode(occupancy_b64), dtype=np.uint8)
    rooms = np.frombuffer(base64.b64decode(room_index_b64), dtype="<i2")
    if occ.size != rows * cols or rooms.size != rows * cols:
        raise GridEncodingError(f"maps are not {rows}×{cols}")
    return GridArrays(
        (origin[0], origin[1]),
        resolution,
        occ.reshape(rows, cols).astype(bool),
        rooms.reshape(rows, cols).astype(np.int16),
        tuple(room_ids),
    )

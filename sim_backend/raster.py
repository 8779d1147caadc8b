"""Rasterise a scene into the occupancy and room maps the robot is given."""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from sim_backend.scene import Point, Scene
from world_model.maps import GridMap

WALL_THICKNESS = 0.10
# Objects lower than this (rugs, mats) do not block the robot.
MIN_BLOCKING_HEIGHT = 0.05
MARGIN = 0.5


def rasterize(scene: Scene, resolution: float = 0.05) -> GridMap:
    """Occupancy and room maps of ``scene`` at ``resolution`` metres a cell.

    Every room edge is a wall unless a door opening crosses it; explicit walls
    are added on top; objects block their footprint.
    """
    if not 0.01 <= resolution <= 0.5:
        raise ValueError(f"resolution: expected 0.01–0.5 m, got {resolution}")
    x0, y0, x1, y1 = scene.bounds()
    origin = (x0 - MARGIN, y0 - MARGIN)
    cols = int(math.ceil((x1 - x0 + 2 * MARGIN) / resolution))
    rows = int(math.ceil((y1 - y0 + 2 * MARGIN) / resolution))

    def px(points: tuple[Point, ...] | list[Point]) -> NDArray[np.int32]:
        # Sub-pixel shift of 4 bits keeps edges where they belong at fine resolutions.
        arr = np.array(
            [[(x - origin[0]) / resolution, (y - origin[1]) / resolution] for x, y in points],
            dtype=np.float64,
        )
        return np.round((arr - 0.5) * 16).astype(np.int32)

    room_index = np.full((rows, cols), -1, dtype=np.int16)
    for i, room in enumerate(scene.rooms):
        layer = np.zeros((rows, cols), dtype=np.uint8)
        cv2.fillPoly(layer, [px(p) for p in room.polygons], 1, lineType=cv2.LINE_8, shift=4)
        room_index[(layer > 0) & (room_index < 0)] = i
    inside = room_index >= 0

    walls = np.zeros((rows, cols), dtype=np.uint8)
    thick = max(1, int(round(WALL_THICKNESS / resolution)))
    for room in scene.rooms:
        for poly in room.polygons:
            cv2.polylines(walls, [px(poly)], True, 1, thickness=thick, lineType=cv2.LINE_8, shift=4)
    for wall in scene.walls:
        t = max(1, int(round(wall.thickness / resolution)))
        p0, p1 = ((int(p[0]), int(p[1])) for p in px(list(wall.segment)))
        cv2.line(walls, p0, p1, 1, thickness=t, shift=4)

    doors = np.zeros((rows, cols), dtype=np.uint8)
    for door in scene.doors:
        (ax, ay), (bx, by) = door.segment
        length = math.hypot(bx - ax, by - ay)
        ux, uy = (bx - ax) / length, (by - ay) / length
        nx, ny = -uy, ux
        depth = WALL_THICKNESS + 2 * resolution
        corners = [
            (ax + nx * depth, ay + ny * depth),
            (bx + nx * depth, by + ny * depth),
            (bx - nx * depth, by - ny * depth),
            (ax - nx * depth, ay - ny * depth),
        ]
        cv2.fillPoly(doors, [px(corners)], 1, lineType=cv2.LINE_8, shift=4)
    # A door to the outside opens the wall but the robot stays within the rooms.
    walls[(doors > 0)] = 0
    occupied = ~inside | (walls > 0)
    door_cells = (doors > 0) & inside
    occupied[door_cells] = False

    objects = np.zeros((rows, cols), dtype=np.uint8)
    for obj in scene.objects:
        if obj.height >= MIN_BLOCKING_HEIGHT:
            cv2.fillPoly(objects, [px(obj.footprint())], 1, lineType=cv2.LINE_8, shift=4)
    occupied |= objects > 0
    return GridMap(origin, resolution, occupied, room_index, scene.room_ids)

"""The simulated RGB-D camera and the research's "source visible" test."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import pytest

from interfaces.messages import ImageHeader, decode
from sim_backend.camera import (
    FIRST_ITEM_ID,
    FLOOR_ID,
    WALL_ID,
    CameraModel,
    Item,
    count_wall_crossings,
    encode_jpeg,
    item_in_view,
    item_pixels,
    render,
    visible_fraction,
    wall_segments,
)
from sim_backend.episode import Source
from sim_backend.raster import rasterize
from sim_backend.scene import Scene, parse_scene


def _scene(
    rooms: list[tuple[str, list[list[float]]]],
    doors: list[dict[str, Any]] | None = None,
    objects: list[dict[str, Any]] | None = None,
) -> Scene:
    return parse_scene(
        {
            "format": "homeemergency-scene",
            "version": 1,
            "name": "t",
            "rooms": [{"id": rid, "type": "other", "polygons": [poly]} for rid, poly in rooms],
            "doors": doors or [],
            "objects": objects or [],
        }
    )


def _box(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


@pytest.fixture(scope="module")
def open_room() -> Scene:
    return _scene([("hall", _box(0, 0, 20, 10))])


@pytest.fixture(scope="module")
def two_rooms() -> Scene:
    # A wall at x = 4 with a door near its north end only.
    return _scene(
        [("a", _box(0, 0, 4, 4)), ("b", _box(4, 0, 8, 4))],
        [{"id": "d", "rooms": ["a", "b"], "segment": [[4, 3.0], [4, 3.9]]}],
    )


def person(x: float, y: float, yaw: float = math.pi / 2) -> Item:
    return Item("person_0", "person", (x, y), (1.7, 0.5), 0.3, yaw)


def test_person_two_metres_ahead_is_visible(open_room: Scene) -> None:
    info = item_in_view(open_room, rasterize(open_room, 0.1), (2.0, 5.0, 0.0), person(4.0, 5.0))
    assert info.fraction > 0.01
    assert info.visible
    assert info.occluded_fraction == pytest.approx(0.0, abs=0.02)
    assert info.distance == pytest.approx(2.0 - 0.25, abs=1e-6)


def test_person_behind_a_wall_is_not_visible(two_rooms: Scene) -> None:
    grid = rasterize(two_rooms, 0.1)
    target = person(6.0, 1.0)
    hidden = item_in_view(two_rooms, grid, (2.0, 1.0, 0.0), target)
    assert hidden.fraction == 0.0 and not hidden.visible
    assert hidden.occluded_fraction == 1.0
    # The same person from inside its room is seen.
    assert item_in_view(two_rooms, grid, (4.3, 1.0, 0.0), target).visible


def test_person_seen_through_a_door_in_line(two_rooms: Scene) -> None:
    through = item_in_view(two_rooms, None, (2.0, 3.45, 0.0), person(5.0, 3.45))
    assert through.visible


def test_person_behind_the_robot_is_not_visible(open_room: Scene) -> None:
    info = item_in_view(open_room, None, (6.0, 5.0, 0.0), person(4.0, 5.0))
    assert info.fraction == 0.0 and not info.visible


def test_seven_metres_away_fails_the_five_metre_rule(open_room: Scene) -> None:
    # Big enough to fill 1 % of the frame at 7 m: only the distance rule rejects it.
    tall = Item("tall", "box", (9.5, 5.0), (1.0, 1.5), 2.0)
    info = item_in_view(open_room, None, (2.0, 5.0, 0.0), tall)
    assert info.fraction >= 0.01
    assert info.distance == pytest.approx(7.0, abs=1e-6)
    assert not info.visible
    near = item_in_view(open_room, None, (5.0, 5.0, 0.0), tall)
    assert near.visible


def test_tall_wardrobe_hides_part_of_the_person() -> None:
    wardrobe = {
        "id": "wardrobe_0",
        "category": "wardrobe",
        "room": "r",
        "position": [3.0, 5.5],
        "size": [0.6, 1.0],
        "height": 2.0,
    }
    empty = _scene([("r", _box(0, 0, 10, 10))])
    furnished = _scene([("r", _box(0, 0, 10, 10))], objects=[wardrobe])
    target = person(4.5, 5.0)
    pose = (1.0, 5.0, 0.0)
    free = item_in_view(empty, None, pose, target)
    hidden = item_in_view(furnished, None, pose, target)
    assert free.visible
    assert 0.0 < hidden.fraction < 0.8 * free.fraction
    assert hidden.occluded_fraction > 0.2


def test_low_furniture_does_not_hide_a_standing_item() -> None:
    table = {
        "id": "t",
        "category": "coffee_table",
        "room": "r",
        "position": [3.0, 5.0],
        "size": [0.6, 1.0],
        "height": 0.4,
    }
    scene = _scene([("r", _box(0, 0, 10, 10))], objects=[table])
    tall = Item("tall", "box", (5.0, 5.0), (0.5, 0.5), 1.8)
    info = item_in_view(scene, None, (1.0, 5.0, 0.0), tall)
    assert info.visible and info.occluded_fraction < 0.5


def _back_project(
    cam: CameraModel, depth: np.ndarray, pose: tuple[float, float, float]
) -> np.ndarray:
    """World (x, y, z) of each pixel from depth, intrinsics and pitch (independent of render)."""
    f = cam.focal_px
    rows, cols = np.mgrid[0 : cam.height, 0 : cam.width]
    right = (cols + 0.5 - cam.width / 2) / f * depth
    down = (rows + 0.5 - cam.height / 2) / f * depth
    fwd = depth
    th = math.radians(cam.pitch_deg)
    # Undo the pitch: camera forward/down to horizontal forward and world up.
    h_fwd = fwd * math.cos(th) + down * math.sin(th)
    z = cam.eye_height + fwd * math.sin(th) - down * math.cos(th)
    x, y, yaw = pose
    wx = x + h_fwd * math.cos(yaw) + right * math.sin(yaw)
    wy = y + h_fwd * math.sin(yaw) - right * math.cos(yaw)
    return np.stack([wx, wy, z], axis=-1)


def test_depth_is_geometric_distance_within_a_cell(open_room: Scene) -> None:
    cam = CameraModel()
    pose = (17.0, 4.0, 0.3)  # facing the east wall at x = 20, about 3 m away
    frame = render(open_room, None, pose, [], cam)
    pts = _back_project(cam, frame.depth, pose)
    wall = frame.semantic == WALL_ID
    floor = (frame.semantic == FLOOR_ID) & (frame.depth > 0)
    assert wall.sum() > 1000 and floor.sum() > 1000
    assert np.all(frame.depth[wall] > 0)
    # Wall pixels lie on one of the room's walls (x = 20 or y = 10 in view).
    on_wall = np.minimum(np.abs(pts[..., 0] - 20.0), np.abs(pts[..., 1] - 10.0))
    assert np.max(on_wall[wall]) < 0.05
    assert np.max(np.abs(pts[..., 2][floor])) < 0.05
    # And the pixel straight ahead (on the optical axis) is at the expected range.
    centre = frame.depth[cam.height // 2, cam.width // 2]
    expected_z = cam.eye_height - 3.0 / math.cos(0.3) * math.tan(math.radians(10))
    assert 0 < expected_z < cam.wall_height  # so the axis meets the wall, not the floor
    assert centre * math.cos(math.radians(10)) == pytest.approx(3.0 / math.cos(0.3), abs=0.05)


def test_beyond_max_range_reads_zero_depth(open_room: Scene) -> None:
    cam = CameraModel(max_range=3.0)
    frame = render(open_room, None, (1.0, 5.0, 0.0), [], cam)
    assert np.all(frame.depth <= 3.0)
    assert np.any((frame.depth == 0) & (frame.semantic == WALL_ID))


def test_semantic_ids_and_labels() -> None:
    scene = _scene(
        [("r", _box(0, 0, 10, 10))],
        objects=[
            {
                "id": "sofa_0",
                "category": "sofa",
                "room": "r",
                "position": [5, 5],
                "size": [2, 1],
                "height": 0.8,
            }
        ],
    )
    fire = Item("fire_0", "fire", (5.0, 7.0), (0.5, 0.5), 0.8)
    frame = render(scene, None, (1.0, 5.0, 0.0), [fire])
    assert frame.labels[FIRST_ITEM_ID] == "sofa_0"
    assert frame.labels[FIRST_ITEM_ID + 1] == "fire_0"
    assert frame.categories[FIRST_ITEM_ID + 1] == "fire"
    assert visible_fraction(frame, "sofa_0") > 0.01
    assert visible_fraction(frame, "fire_0") == visible_fraction(frame, FIRST_ITEM_ID + 1) > 0
    # Fire is drawn bright and warm whatever its distance.
    fire_px = frame.rgb[frame.semantic == FIRST_ITEM_ID + 1].astype(int)
    assert np.all(fire_px[:, 0] > 200) and np.all(fire_px[:, 2] < 120)
    assert frame.rgb.dtype == np.uint8 and frame.depth.dtype == np.float32
    assert frame.semantic.dtype == np.int32


def test_fire_source_on_or_around_its_object() -> None:
    scene = _scene(
        [("k", _box(0, 0, 5, 5))],
        objects=[
            {
                "id": "stove_0",
                "category": "stove",
                "room": "k",
                "position": [2.5, 4.5],
                "size": [0.8, 0.6],
                "height": 0.9,
            }
        ],
    )
    pose = (2.5, 1.5, math.pi / 2)
    # Short flames burn on the stove top.
    flames = Item.from_source(
        Source("fire", "k", (2.5, 4.5), (0.5, 0.4), 0.5, object_id="stove_0"), scene
    )
    assert flames.base == pytest.approx(0.9) and flames.category == "fire"
    assert item_in_view(scene, None, pose, flames).visible
    # The generator's fire: wider and taller than the stove, it engulfs it.
    engulfing = Item.from_source(
        Source("fire", "k", (2.5, 4.5), (1.0, 0.8), 1.2, object_id="stove_0"), scene
    )
    assert engulfing.base == 0.0
    frame = render(scene, None, pose, [engulfing])
    assert visible_fraction(frame, "stove_0") == 0.0
    assert item_in_view(scene, None, pose, engulfing).visible


def test_jpeg_decodes_to_the_frame_size(open_room: Scene) -> None:
    frame = render(open_room, None, (2.0, 5.0, 0.0), [person(4.0, 5.0)])
    img = cv2.imdecode(np.frombuffer(encode_jpeg(frame.rgb, 80), np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape == (120, 160, 3)
    payload, attachment = frame.to_image_message(12.5, 7, (2.0, 5.0, 0.0))
    header = decode(ImageHeader, attachment)
    assert (header.width, header.height, header.seq, header.t) == (160, 120, 7, 12.5)
    assert header.pose is not None and header.pose.x == 2.0
    decoded = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_COLOR)
    # Colour order survives the round trip: the person's skin is redder than blue.
    mask = frame.semantic == FIRST_ITEM_ID
    assert decoded is not None
    assert decoded[..., 2][mask].mean() > decoded[..., 0][mask].mean()


def test_doors_open_the_walls_of_the_example_home() -> None:
    from pathlib import Path

    from sim_backend.scene import load_scene

    home = load_scene(Path(__file__).parents[2] / "sim_backend/homes/example_home.json")
    walls = wall_segments(home)
    # Straight through the kitchen door: no wall; through the hallway wall beside it: one.
    assert count_wall_crossings(walls, (5.25, 7.45), (3.5, 7.45)) == 0
    assert count_wall_crossings(walls, (5.25, 6.0), (3.5, 6.0)) == 1


def test_bad_camera_settings_name_the_field() -> None:
    with pytest.raises(ValueError, match="hfov_deg"):
        CameraModel(hfov_deg=0.0)
    with pytest.raises(ValueError, match="eye_height"):
        CameraModel(eye_height=3.0)


def test_an_extra_item_with_an_object_id_stands_in_for_it() -> None:
    pile = {
        "id": "clothes_pile_0",
        "category": "clothes_pile",
        "room": "r",
        "position": [4.0, 5.0],
        "size": [0.5, 0.4],
        "height": 0.2,
    }
    scene = _scene([("r", _box(0, 0, 10, 10))], objects=[pile])
    as_item = Item("clothes_pile_0", "clothes_pile", (4.0, 5.0), (0.5, 0.4), 0.2)
    frame = render(scene, None, (2.5, 5.0, 0.0), [as_item])
    assert visible_fraction(frame, FIRST_ITEM_ID) == 0.0  # the scene object's slot is empty
    assert FIRST_ITEM_ID not in frame.labels
    assert (
        visible_fraction(frame, "clothes_pile_0") == visible_fraction(frame, FIRST_ITEM_ID + 1) > 0
    )
    assert item_in_view(scene, None, (2.5, 5.0, 0.0), as_item).fraction > 0.0


def test_counting_only_the_pixels_that_can_show_an_item_is_exact() -> None:
    """The visibility test traces only rays that could meet the item; it must count
    exactly what the whole rendered frame shows, from every side and distance."""
    from sim_backend.homegen import generate_home

    scene = generate_home(7)
    rng = np.random.default_rng(3)
    checked = seen = 0
    for obj in scene.objects[:12]:
        for base in (0.0, 0.9):
            item = Item("target", "fire", obj.position, (0.6, 0.4), 0.5, obj.yaw, base)
            for _ in range(12):
                r, a = rng.uniform(0.2, 5.0), rng.uniform(-math.pi, math.pi)
                x = obj.position[0] + r * math.cos(a)
                y = obj.position[1] + r * math.sin(a)
                yaw = math.atan2(obj.position[1] - y, obj.position[0] - x) + rng.normal(0, 0.8)
                for cam in (CameraModel(), CameraModel(width=64, height=48)):
                    frame = render(scene, None, (x, y, yaw), [item], cam)
                    full = int(np.count_nonzero(frame.semantic == frame.id_of("target")))
                    assert item_pixels(scene, (x, y, yaw), [item], cam) == full
                    checked += 1
                    seen += full > 0
    assert checked == 576 and seen > 100

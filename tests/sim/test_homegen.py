"""Procedural homes: valid for the robot, varied like the research's scenes, seeded."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim_backend.homegen import (
    AREA_RANGE,
    DOOR_CORNER_GAP,
    check_home,
    derive_seed,
    generate_home,
    generate_homes,
    home_stats,
)
from sim_backend.raster import MIN_BLOCKING_HEIGHT, rasterize
from sim_backend.scene import OUTSIDE, Scene, SceneObject, load_scene

SEEDS = range(6)


@pytest.fixture(scope="module")
def homes() -> list[Scene]:
    return [generate_home(s) for s in SEEDS]


def _aabb(obj: SceneObject) -> tuple[float, float, float, float]:
    pts = obj.footprint()
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    return (min(xs), min(ys), max(xs), max(ys))


def test_room_counts_areas_and_required_types(homes: list[Scene]) -> None:
    for home in homes:
        assert 5 <= len(home.rooms) <= 10, home.name
        assert AREA_RANGE[0] <= home.floor_area() <= AREA_RANGE[1], home.name
        types = {r.type for r in home.rooms}
        assert {"kitchen", "living_room", "bedroom", "bathroom"} <= types


def test_mean_room_count_is_about_seven() -> None:
    counts = [len(generate_home(s).rooms) for s in range(100, 120)]
    assert 6.0 <= float(np.mean(counts)) <= 8.0
    assert len(set(counts)) >= 3  # homes differ in size


def test_every_room_reachable_with_free_floor(homes: list[Scene]) -> None:
    for home in homes:
        assert check_home(home) == []
        grid = rasterize(home, 0.05)
        field, _ = grid.distance_field(*home.room("living_room").centroid(), radius=0.25)
        for i, rid in enumerate(grid.room_ids):
            reached = np.isfinite(field) & (grid.room_index == i)
            assert reached.sum() * 0.05**2 >= 1.5, (home.name, rid)


def test_doors_fit_their_walls_and_one_leads_outside(homes: list[Scene]) -> None:
    for home in homes:
        outside = [d for d in home.doors if OUTSIDE in d.rooms]
        assert len(outside) == 1
        for door in home.doors:
            assert door.width >= 0.7 - 1e-6, door
            if door.width > 1.0 + 1e-6:
                # Wider openings join living, kitchen and dining areas (or a corridor to them).
                assert set(door.rooms) & {"living_room", "kitchen", "dining_room"}, door
                continue
            for rid in door.rooms:
                if rid == OUTSIDE:
                    continue
                corners = home.room(rid).polygons[0]
                for end in door.segment:
                    gap = min(math.dist(end, c) for c in corners)
                    assert gap >= DOOR_CORNER_GAP - 1e-6, (home.name, door.id, rid)


def test_room_graphs_are_like_real_floor_plans() -> None:
    """Over many homes: rooms reached only through other rooms, dead ends, rooms with
    two doors, wide openings, open plans and homes with two corridors, doors 0.7–1.0 m."""
    homes = [generate_home(s) for s in range(200, 224)]
    stats = [home_stats(h) for h in homes]
    assert max(int(s["depth"]) for s in stats) >= 3
    assert all(int(s["dead_ends"]) >= 1 for s in stats)
    assert sum(int(s["two_door_rooms"]) >= 1 for s in stats) >= len(homes) // 2
    halls = [sum(r.type == "hallway" for r in h.rooms) for h in homes]
    assert 0 in halls and 2 in halls and 1 in halls
    doors = [d for h in homes for d in h.doors]
    assert any(d.width > 1.3 for d in doors)  # open boundaries
    narrow = [d.width for d in doors if d.width <= 1.0]
    assert min(narrow) < 0.8 and max(narrow) > 0.9
    # Some rooms are not reached from the corridor or the entrance room directly.
    behind = sum(int(s["rooms_behind"]) for s in stats)
    assert behind >= len(homes) // 2
    mean_rooms = float(np.mean([len(h.rooms) for h in homes]))
    assert 6.0 <= mean_rooms <= 8.0


def test_objects_inside_their_rooms_and_not_overlapping(homes: list[Scene]) -> None:
    for home in homes:
        floor_items = []
        for obj in home.objects:
            x0, y0, x1, y1 = _aabb(obj)
            room = home.room(obj.room)
            corners = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
            assert all(room.contains(x, y) for x, y in corners), obj
            on_something = any(
                o is not obj and o.height < obj.height and _contains(_aabb(o), (x0, y0, x1, y1))
                for o in home.objects
            )
            if obj.height >= MIN_BLOCKING_HEIGHT and not on_something:
                floor_items.append((obj, (x0, y0, x1, y1)))
        for i, (a, ba) in enumerate(floor_items):
            for b, bb in floor_items[i + 1 :]:
                assert not _overlap(ba, bb), (home.name, a.id, b.id)


def test_fire_sources_present(homes: list[Scene]) -> None:
    for home in homes:
        cats = {o.category for o in home.objects}
        assert "stove" in cats and "sofa" in cats and "bed" in cats and "toilet" in cats


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    generate_homes(2, 5, a, pictures=True)
    generate_homes(2, 5, b, pictures=True)
    for name in ("home_000.json", "home_001.json", "home_000.png"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # The file reads back (validated) to exactly the generated home.
    assert load_scene(a / "home_001.json") == generate_home(derive_seed(5, "scene", 1), "home_001")
    assert (a / "home_000.json").read_bytes() != (a / "home_001.json").read_bytes()


def _overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    eps = 1e-6
    apart_x = a[2] <= b[0] + eps or b[2] <= a[0] + eps
    apart_y = a[3] <= b[1] + eps or b[3] <= a[1] + eps
    return not (apart_x or apart_y)


def _contains(outer: tuple[float, ...], inner: tuple[float, ...]) -> bool:
    eps = 1e-6
    return (
        outer[0] - eps <= inner[0]
        and outer[1] - eps <= inner[1]
        and inner[2] <= outer[2] + eps
        and inner[3] <= outer[3] + eps
    )


def test_draw_home_with_posterior_path_and_markers(tmp_path: Path, homes: list[Scene]) -> None:
    from matplotlib.figure import Figure

    from sim_backend.drawing import draw_home

    home = homes[0]
    fig = Figure()
    ax = fig.add_subplot(1, 1, 1)
    posterior = {rid: i / len(home.rooms) for i, rid in enumerate(home.room_ids)}
    path = [home.room(rid).centroid() for rid in home.room_ids[:3]]
    out = draw_home(
        home,
        tmp_path / "p.png",
        grid=rasterize(home, 0.1),
        ax=ax,
        room_colors=posterior,
        trajectory=path,
        source=path[-1],
        start=(*path[0], 0.5),
        title="posterior",
    )
    assert out is fig
    assert len(fig.axes) == 2  # the plan and its colour bar
    assert ax.get_title() == "posterior"
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Every room is labelled with its id and type.
    labels = {t.get_text() for t in ax.texts}
    assert all(f"{r.id}\n({r.type})" in labels for r in home.rooms)

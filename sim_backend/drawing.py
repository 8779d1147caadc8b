"""Top-down pictures of a home: rooms, walls, doors, furniture, a robot's path.

One function, :func:`draw_home`, serves the generator's previews, the demo and
the benchmark's trajectory plots. It draws into a given matplotlib ``Axes`` or
makes its own ``Figure`` (without pyplot, so no display is needed and no global
backend changes), and writes a PNG when given a path.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_backend.scene import FIRE_SOURCES, OUTSIDE, Scene

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from world_model.maps import GridMap

# Categories worth a label: possible fire sources and the verifier's decoys.
NOTABLE_CATEGORIES = frozenset(FIRE_SOURCES) | {
    "clothes_pile",
    "box",
    "suitcase",
    "fridge",
    "bed",
    "sofa",
    "bathtub",
    "toilet",
}
_ROOM_FILL = {
    "kitchen": "#f6e7c1",
    "living_room": "#d9ead3",
    "dining_room": "#fce5cd",
    "bedroom": "#d0e0f3",
    "bathroom": "#d9f2f2",
    "office": "#e6d9f2",
    "hallway": "#eeeeee",
    "laundry": "#f2f2d9",
    "other": "#f2f2f2",
}
_OBJECT_FILL = "#8c7b6b"
_LOW_OBJECT_FILL = "#cdbfae"  # rugs and other things the robot drives over


def draw_home(
    scene: Scene,
    path: str | Path | None = None,
    grid: GridMap | None = None,
    ax: Axes | None = None,
    room_colors: Mapping[str, float] | None = None,
    trajectory: Sequence[tuple[float, float]] | None = None,
    source: tuple[float, float] | None = None,
    start: tuple[float, float] | tuple[float, float, float] | None = None,
    title: str = "",
    color_label: str = "P(room)",
    cmap: str = "viridis",
    label_objects: bool = True,
    visits: Sequence[tuple[str, tuple[float, float]]] | None = None,
    sound: tuple[float, float, float, float | None] | None = None,
    end: tuple[float, float, float] | None = None,
) -> Figure:
    """Draw ``scene`` top-down; save a PNG to ``path`` if given; return the figure.

    ``grid`` shows an occupancy map underneath; ``room_colors`` fills each room
    by a value (e.g. a posterior) with a colour bar; ``trajectory`` is a list of
    (x, y); ``start`` may carry a yaw (radians) drawn as an arrow. ``visits``
    numbers the rooms in the order they were searched (name, where to mark);
    ``sound`` is (x, y, direction, σ) in radians, drawn as a ray with a ±σ wedge
    from where it was heard; ``end`` is the final pose (x, y, yaw).
    """
    # Figure objects, never pyplot: no global backend switch and nothing to close.
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    x0, y0, x1, y1 = scene.bounds()
    if ax is None:
        span = max(x1 - x0, y1 - y0, 1.0)
        fig = Figure(figsize=(8.0 * (x1 - x0 + 1) / span + 1.5, 8.0 * (y1 - y0 + 1) / span + 0.5))
        ax = fig.add_subplot(1, 1, 1)
    else:
        parent = ax.get_figure()
        if not isinstance(parent, Figure):
            raise ValueError("ax: expected axes that belong to a matplotlib Figure")
        fig = parent

    if grid is not None:
        ox, oy = grid.origin
        rows, cols = grid.shape
        extent = (ox, ox + cols * grid.resolution, oy, oy + rows * grid.resolution)
        ax.imshow(
            grid.occupied.astype(np.float32),
            origin="lower",
            extent=extent,
            cmap="Greys",
            vmin=0.0,
            vmax=2.5,
            alpha=0.9,
            zorder=0,
            interpolation="nearest",
        )

    norm = None
    colours = None
    values_by_room = {k: float(v) for k, v in (room_colors or {}).items()}
    if values_by_room:
        values = list(values_by_room.values())
        norm = Normalize(vmin=min(0.0, min(values)), vmax=max(max(values), 1e-9))
        colours = colormaps[cmap]
    for room in scene.rooms:
        if colours is not None and norm is not None and room.id in values_by_room:
            fill: Any = colours(norm(values_by_room[room.id]))
        else:
            fill = _ROOM_FILL.get(room.type, "#f2f2f2")
        for poly in room.polygons:
            ax.add_patch(
                Polygon(
                    poly,
                    closed=True,
                    facecolor=fill,
                    edgecolor="#333333",
                    linewidth=2.0,
                    alpha=0.55 if grid is not None else 1.0,
                    zorder=1,
                )
            )
        cx, cy = room.centroid()
        ax.text(
            cx,
            cy,
            f"{room.id}\n({room.type})",
            ha="center",
            va="center",
            fontsize=7,
            color="#222222",
            zorder=6,
            alpha=0.8,
        )

    for wall in scene.walls:
        (ax0, ay0), (bx0, by0) = wall.segment
        ax.plot([ax0, bx0], [ay0, by0], color="#333333", linewidth=2.0, zorder=2)

    for door in scene.doors:
        (dx0, dy0), (dx1, dy1) = door.segment
        outside = OUTSIDE in door.rooms
        # A white gap in the wall, then a coloured marker for the opening.
        ax.plot(
            [dx0, dx1], [dy0, dy1], color="white", linewidth=4.0, zorder=3, solid_capstyle="butt"
        )
        ax.plot(
            [dx0, dx1],
            [dy0, dy1],
            color="#c0392b" if outside else "#2e86c1",
            linewidth=1.5,
            zorder=4,
            solid_capstyle="butt",
        )

    for obj in scene.objects:
        low = obj.height < 0.05
        ax.add_patch(
            Polygon(
                obj.footprint(),
                closed=True,
                facecolor=_LOW_OBJECT_FILL if low else _OBJECT_FILL,
                edgecolor="#4d4036",
                linewidth=0.6,
                alpha=0.5 if low else 0.85,
                zorder=2 if low else 3,
            )
        )
        if label_objects and obj.category in NOTABLE_CATEGORIES:
            ax.text(
                obj.position[0],
                obj.position[1],
                obj.category,
                fontsize=5,
                ha="center",
                va="center",
                color="#1a1a1a",
                zorder=7,
            )

    if trajectory:
        xs = [p[0] for p in trajectory]
        ys = [p[1] for p in trajectory]
        ax.plot(xs, ys, color="#27ae60", linewidth=1.8, zorder=8, label="trajectory")
    if start is not None:
        ax.plot(
            start[0],
            start[1],
            marker="o",
            markersize=8,
            color="#2471a3",
            zorder=9,
            linestyle="none",
            label="start",
        )
        if len(start) == 3:
            yaw = start[2]
            ax.annotate(
                "",
                xy=(start[0] + 0.6 * math.cos(yaw), start[1] + 0.6 * math.sin(yaw)),
                xytext=(start[0], start[1]),
                arrowprops={"arrowstyle": "->", "color": "#2471a3", "lw": 1.5},
                zorder=9,
            )
    if source is not None:
        ax.plot(
            source[0],
            source[1],
            marker="*",
            markersize=14,
            color="#e74c3c",
            zorder=9,
            linestyle="none",
            label="source",
        )
    if sound is not None:
        from matplotlib.patches import Wedge

        sx, sy, direction, sigma = sound
        reach = 0.45 * max(x1 - x0, y1 - y0)
        if sigma is not None and sigma > 0:
            lo, hi = math.degrees(direction - sigma), math.degrees(direction + sigma)
            ax.add_patch(
                Wedge(
                    (sx, sy),
                    reach,
                    lo,
                    hi,
                    facecolor="#f39c12",
                    alpha=0.18,
                    edgecolor="none",
                    zorder=5,
                )
            )
        label = f"sound direction {math.degrees(direction):.0f}°"
        if sigma is not None:
            label += f" ± {math.degrees(sigma):.0f}° (σ)"
        ax.plot(
            [sx, sx + reach * math.cos(direction)],
            [sy, sy + reach * math.sin(direction)],
            color="#e67e22",
            linewidth=1.6,
            linestyle="--",
            zorder=8,
            label=label,
        )
    if visits:
        for i, (_room, (vx, vy)) in enumerate(visits, start=1):
            ax.annotate(
                str(i),
                (vx, vy + 0.55),
                ha="center",
                va="center",
                fontsize=9,
                fontweight="bold",
                color="white",
                zorder=10,
                bbox={"boxstyle": "circle,pad=0.25", "facecolor": "#1f3a5f", "edgecolor": "white"},
            )
        ax.plot([], [], " ", label="1, 2, … order the rooms were searched")
    if end is not None:
        ex, ey, eyaw = end
        ax.plot(
            ex,
            ey,
            marker="s",
            markersize=8,
            color="#8e44ad",
            zorder=9,
            linestyle="none",
            label="end pose",
        )
        ax.annotate(
            "",
            xy=(ex + 0.6 * math.cos(eyaw), ey + 0.6 * math.sin(eyaw)),
            xytext=(ex, ey),
            arrowprops={"arrowstyle": "->", "color": "#8e44ad", "lw": 1.5},
            zorder=9,
        )
    if trajectory or start is not None or source is not None or sound or visits or end:
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)

    if norm is not None and colours is not None:
        fig.colorbar(ScalarMappable(norm=norm, cmap=colours), ax=ax, shrink=0.7, label=color_label)
    ax.set_xlim(x0 - 0.5, x1 + 0.5)
    ax.set_ylim(y0 - 0.5, y1 + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    if path is not None:
        import io

        from interfaces.files import atomic_write_bytes

        buf = io.BytesIO()
        # No timestamp or version in the metadata: the same scene gives the same bytes.
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight", metadata={"Software": None})
        atomic_write_bytes(Path(path), buf.getvalue())
    return fig

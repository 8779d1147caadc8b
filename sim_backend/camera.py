"""The simulated robot's egocentric RGB-D camera, rendered from the scene.

The home is a 2.5-D box world: walls are full-height planes along every room
edge except where a door opens it, the floor and ceiling are horizontal planes,
and every object (and every extra item such as a fallen person or a fire) is a
prism: its rotated footprint rectangle extruded from ``base`` to
``base + height``.

Rendering is exact for that world and cheap: the camera's pitch and intrinsics
are fixed, so every pixel's horizontal azimuth, horizontal-to-vertical slope
and depth scale are computed once per :class:`CameraModel`. Each frame casts a
few hundred 2-D rays (twice the image width, in azimuth bins) against the wall
segments and the box footprints, then resolves every pixel in numpy: the first
of floor, ceiling, wall or box entry along its 3-D ray wins (a per-pixel depth
test, so occlusion by walls and taller furniture is right).

Depth is z-depth along the optical axis in metres, as an RGB-D sensor reports
it; pixels beyond ``max_range`` (or showing nothing) read 0.
"""

from __future__ import annotations

import functools
import math
import weakref
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from interfaces.messages import ImageHeader, Pose
from sim_backend.episode import Source
from sim_backend.scene import Scene
from world_model.maps import GridMap

FLOOR_ID = 0
WALL_ID = 1
NONE_ID = 2  # ceiling, or nothing at all (outside through an open front door)
FIRST_ITEM_ID = 3

WALL_HEIGHT = 2.5
# A door opening on a room edge must lie this close to the edge's line.
_DOOR_ON_EDGE_TOL = 0.05

PoseLike = tuple[float, float, float]
FloatArray = NDArray[np.float64]

# Base colours (RGB) per semantic category; anything else gets a stable hashed colour.
PALETTE: dict[str, tuple[int, int, int]] = {
    "floor": (150, 118, 84),
    "wall": (214, 208, 196),
    "ceiling": (236, 236, 232),
    "none": (20, 24, 32),
    "person": (222, 170, 140),
    "fire": (255, 140, 20),
    "alarm": (245, 245, 245),
    "box": (176, 136, 84),
    "suitcase": (40, 60, 110),
    "clothes_pile": (90, 110, 160),
    "candle": (250, 230, 200),
    "tv": (30, 30, 34),
    "bed": (200, 200, 220),
    "sofa": (120, 70, 60),
    "wardrobe": (120, 84, 52),
    "bookshelf": (110, 78, 50),
    "shelf": (130, 96, 64),
    "stove": (60, 60, 64),
    "fridge": (235, 235, 238),
    "counter": (180, 170, 160),
    "dining_table": (140, 100, 64),
    "coffee_table": (140, 100, 64),
    "desk": (150, 110, 70),
    "chair": (100, 80, 60),
    "office_chair": (40, 40, 44),
    "bathtub": (245, 245, 250),
    "toilet": (245, 245, 250),
    "sink": (230, 230, 235),
}
# Items that glow: not darkened with distance, drawn with a flame gradient.
EMISSIVE = frozenset({"fire"})
_FIRE_TOP = np.array([255.0, 236.0, 90.0])


def category_colour(category: str) -> tuple[int, int, int]:
    """The palette colour of ``category`` (stable across runs for unknown ones)."""
    if category in PALETTE:
        return PALETTE[category]
    h = zlib.crc32(category.encode())
    return (64 + h % 160, 64 + (h >> 8) % 160, 64 + (h >> 16) % 160)


@dataclass(frozen=True)
class CameraModel:
    """Pinhole RGB-D camera on the robot, looking forward and slightly down."""

    width: int = 160
    height: int = 120
    hfov_deg: float = 90.0
    max_range: float = 8.0
    eye_height: float = 1.0
    pitch_deg: float = -10.0
    wall_height: float = WALL_HEIGHT
    jpeg_quality: int = 85
    # 2-D rays cast per image column; 2 keeps the azimuth error under a cell at 5 m.
    azimuth_oversample: int = 2

    def __post_init__(self) -> None:
        if not 8 <= self.width <= 4096:
            raise ValueError(f"width: expected 8–4096 pixels, got {self.width}")
        if not 8 <= self.height <= 4096:
            raise ValueError(f"height: expected 8–4096 pixels, got {self.height}")
        if not 10.0 <= self.hfov_deg <= 170.0:
            raise ValueError(f"hfov_deg: expected 10–170 degrees, got {self.hfov_deg}")
        if not self.max_range > 0.0:
            raise ValueError(
                f"max_range: expected a positive distance in metres, got {self.max_range}"
            )
        if not 0.0 < self.eye_height < self.wall_height:
            raise ValueError(
                f"eye_height: expected a height between the floor and the ceiling "
                f"({self.wall_height} m), got {self.eye_height}"
            )
        if not -80.0 <= self.pitch_deg <= 80.0:
            raise ValueError(f"pitch_deg: expected -80–80 degrees, got {self.pitch_deg}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality: expected 1–100, got {self.jpeg_quality}")
        if not 1 <= self.azimuth_oversample <= 8:
            raise ValueError(f"azimuth_oversample: expected 1–8, got {self.azimuth_oversample}")

    @property
    def focal_px(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)


@dataclass(frozen=True)
class _PixelRays:
    """Per-pixel ray constants of a camera model (flattened, row-major)."""

    bin_of_pixel: NDArray[np.intp]
    bin_azimuth: FloatArray  # relative to the robot's yaw, left positive
    slope: FloatArray  # vertical rise per metre of horizontal travel
    horiz_norm: FloatArray  # horizontal length of the ray whose optical component is 1


@functools.lru_cache(maxsize=16)
def _pixel_rays(cam: CameraModel) -> _PixelRays:
    f = cam.focal_px
    u = np.arange(cam.width) + 0.5 - cam.width / 2.0
    v = np.arange(cam.height) + 0.5 - cam.height / 2.0
    left = np.broadcast_to(-u[None, :] / f, (cam.height, cam.width)).ravel()
    up = np.broadcast_to(-v[:, None] / f, (cam.height, cam.width)).ravel()
    th = math.radians(cam.pitch_deg)
    fwd = math.cos(th) - up * math.sin(th)
    vert = math.sin(th) + up * math.cos(th)
    horiz = np.hypot(fwd, left)
    az = np.arctan2(left, fwd)
    k = cam.width * cam.azimuth_oversample
    lo, hi = float(az.min()), float(az.max())
    bins = np.linspace(lo, hi, k)
    idx = np.rint((az - lo) / ((hi - lo) / (k - 1))).astype(np.intp)
    return _PixelRays(idx, bins, vert / horiz, horiz)


@dataclass(frozen=True)
class Item:
    """A thing to draw that is not a scene object: a fallen person, a fire, a dropped box."""

    id: str
    category: str
    position: tuple[float, float]
    size: tuple[float, float]
    height: float
    yaw: float = 0.0
    base: float = 0.0  # elevation of its bottom face (a fire on a stove top)

    def __post_init__(self) -> None:
        if self.size[0] <= 0 or self.size[1] <= 0:
            raise ValueError(f"size: both sides must be positive, got {self.size}")
        if self.height <= 0:
            raise ValueError(f"height: must be positive, got {self.height}")
        if self.base < 0:
            raise ValueError(f"base: must not be negative, got {self.base}")

    @classmethod
    def from_source(
        cls, source: Source, scene: Scene | None = None, item_id: str = "source"
    ) -> Item:
        """The item an episode's sound source shows the camera.

        ``source.height`` is the top of what the camera must see, from the floor
        (the episode generator makes a fire a flame-coloured shell a little
        wider than its object and 0.3 m taller). A fire no taller than its
        object instead burns on top of it, so it is never hidden inside it. A
        person, box or suitcase lies on the floor, and so does the alarm of a
        fire negative: a portable unit standing where the sound is, so that
        "finding the source" is possible for negatives as for positives (a
        ceiling detector never fills 1 % of a forward-looking frame).
        """
        base = 0.0
        if source.kind == "fire" and scene is not None and source.object_id:
            top = next((o.height for o in scene.objects if o.id == source.object_id), 0.0)
            if source.height <= top:
                base = top
        return cls(
            item_id, source.kind, source.position, source.size, source.height, source.yaw, base
        )


@dataclass
class Frame:
    """One RGB-D frame with its semantic mask (``labels``: id -> object/item id)."""

    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    semantic: NDArray[np.int32]
    labels: dict[int, str]
    categories: dict[int, str] = field(default_factory=dict)
    hfov_deg: float = 90.0

    def id_of(self, label: str) -> int:
        for k, v in self.labels.items():
            if v == label:
                return k
        raise KeyError(label)

    def to_image_message(
        self, t: float, seq: int, pose: Pose | PoseLike | None = None, quality: int = 85
    ) -> tuple[bytes, bytes]:
        """(JPEG payload, :class:`ImageHeader` attachment) for the camera key."""
        if pose is not None and not isinstance(pose, Pose):
            pose = Pose(x=float(pose[0]), y=float(pose[1]), yaw=float(pose[2]), t=t)
        h, w = self.semantic.shape
        header = ImageHeader(
            width=int(w), height=int(h), t=t, seq=seq, hfov_deg=self.hfov_deg, pose=pose
        )
        return encode_jpeg(self.rgb, quality), header.encode()


def encode_jpeg(rgb: NDArray[np.uint8], quality: int = 85) -> bytes:
    """JPEG bytes of an RGB image (OpenCV wants BGR)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb: expected an HxWx3 uint8 image, got {rgb.shape} {rgb.dtype}")
    if not 1 <= quality <= 100:
        raise ValueError(f"quality: expected 1–100, got {quality}")
    ok, buf = cv2.imencode(
        ".jpg", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise RuntimeError("cv2.imencode failed to encode a JPEG")
    return bytes(buf.tobytes())


# --- scene geometry, prepared once per scene ---------------------------------------


@dataclass(frozen=True)
class _Boxes:
    ids: tuple[str, ...]
    categories: tuple[str, ...]
    centre: FloatArray  # (B, 2)
    half: FloatArray  # (B, 2)
    cos: FloatArray
    sin: FloatArray
    base: FloatArray
    top: FloatArray

    @classmethod
    def build(cls, items: Sequence[Item]) -> _Boxes:
        return cls(
            tuple(i.id for i in items),
            tuple(i.category for i in items),
            np.array([i.position for i in items], dtype=float).reshape(-1, 2),
            np.array([(i.size[0] / 2, i.size[1] / 2) for i in items], dtype=float).reshape(-1, 2),
            np.cos([i.yaw for i in items]).astype(float),
            np.sin([i.yaw for i in items]).astype(float),
            np.array([i.base for i in items], dtype=float),
            np.array([i.base + i.height for i in items], dtype=float),
        )

    def __len__(self) -> int:
        return len(self.ids)

    def concat(self, other: _Boxes) -> _Boxes:
        if not len(other):
            return self
        return _Boxes(
            self.ids + other.ids,
            self.categories + other.categories,
            np.concatenate([self.centre, other.centre]),
            np.concatenate([self.half, other.half]),
            np.concatenate([self.cos, other.cos]),
            np.concatenate([self.sin, other.sin]),
            np.concatenate([self.base, other.base]),
            np.concatenate([self.top, other.top]),
        )


@dataclass(frozen=True)
class CameraScene:
    """A scene's wall segments and object boxes, ready to ray-cast."""

    walls: FloatArray  # (S, 4): x0, y0, x1, y1
    objects: _Boxes

    @functools.cached_property
    def digest(self) -> str:
        """A checksum of the geometry the camera sees (walls and object boxes)."""
        b = self.objects
        crc = zlib.crc32(np.ascontiguousarray(self.walls).tobytes())
        for a in (b.centre, b.half, b.cos, b.sin, b.base, b.top):
            crc = zlib.crc32(np.ascontiguousarray(a).tobytes(), crc)
        return f"{crc:08x}"

    @classmethod
    def prepare(cls, scene: Scene) -> CameraScene:
        """Prepared geometry of ``scene``, cached while the scene object lives."""
        key = id(scene)
        hit = _PREPARED.get(key)
        if hit is not None and hit[0]() is scene:
            return hit[1]
        prepared = cls(wall_segments(scene), _Boxes.build(scene_items(scene)))
        _PREPARED[key] = (weakref.ref(scene), prepared)
        if len(_PREPARED) > 32:
            for k in [k for k, (ref, _) in _PREPARED.items() if ref() is None]:
                del _PREPARED[k]
        return prepared


_PREPARED: dict[int, tuple[weakref.ref[Scene], CameraScene]] = {}


def scene_items(scene: Scene) -> list[Item]:
    """Scene objects as boxes standing on the floor (flat rugs are skipped)."""
    return [
        Item(o.id, o.category, o.position, o.size, o.height, o.yaw)
        for o in scene.objects
        if o.height > 0.0
    ]


def wall_segments(scene: Scene) -> FloatArray:
    """Every room edge minus the door openings on it, plus explicit walls; (S, 4).

    Collinear overlapping edges (two rooms sharing a wall, split differently)
    are merged first, so a straight line crosses each physical wall once.
    """
    lines: dict[tuple[float, float, float], list[tuple[float, float]]] = {}
    for room in scene.rooms:
        for poly in room.polygons:
            n = len(poly)
            for i in range(n):
                _add_to_line(lines, poly[i], poly[(i + 1) % n])
    out: list[tuple[float, float, float, float]] = []
    for (ux, uy, off), spans in lines.items():
        # A point on the line at parameter t is t * u + off * n, with n = (-uy, ux).
        for lo, hi in _union(spans):
            a = (lo * ux - off * uy, lo * uy + off * ux)
            b = (hi * ux - off * uy, hi * uy + off * ux)
            out.extend(_subtract_doors(a, b, scene))
    for wall in scene.walls:
        (ax, ay), (bx, by) = wall.segment
        out.append((ax, ay, bx, by))
    return np.array(sorted(out), dtype=float).reshape(-1, 4)


def _add_to_line(
    lines: dict[tuple[float, float, float], list[tuple[float, float]]],
    a: tuple[float, float],
    b: tuple[float, float],
) -> None:
    ex, ey = b[0] - a[0], b[1] - a[1]
    length = math.hypot(ex, ey)
    if length < 1e-9:
        return
    ux, uy = ex / length, ey / length
    if ux < -1e-12 or (abs(ux) <= 1e-12 and uy < 0):
        ux, uy = -ux, -uy
    off = -a[0] * uy + a[1] * ux
    key = (round(ux, 6) + 0.0, round(uy, 6) + 0.0, round(off, 4) + 0.0)
    ta, tb = a[0] * ux + a[1] * uy, b[0] * ux + b[1] * uy
    lines.setdefault(key, []).append((min(ta, tb), max(ta, tb)))


def _union(spans: list[tuple[float, float]]) -> list[tuple[float, float]]:
    merged: list[tuple[float, float]] = []
    for lo, hi in sorted(spans):
        if merged and lo <= merged[-1][1] + 1e-9:
            merged[-1] = (merged[-1][0], max(merged[-1][1], hi))
        else:
            merged.append((lo, hi))
    return merged


def _subtract_doors(
    a: tuple[float, float], b: tuple[float, float], scene: Scene
) -> list[tuple[float, float, float, float]]:
    ex, ey = b[0] - a[0], b[1] - a[1]
    length = math.hypot(ex, ey)
    if length < 1e-9:
        return []
    ux, uy = ex / length, ey / length
    gaps: list[tuple[float, float]] = []
    for door in scene.doors:
        ts = []
        for px, py in door.segment:
            dx, dy = px - a[0], py - a[1]
            if abs(dx * uy - dy * ux) > _DOOR_ON_EDGE_TOL:
                break
            ts.append(dx * ux + dy * uy)
        else:
            lo, hi = max(0.0, min(ts)), min(length, max(ts))
            if hi > lo:
                gaps.append((lo, hi))
    pieces: list[tuple[float, float, float, float]] = []
    t = 0.0
    for lo, hi in sorted(gaps):
        if lo > t + 1e-9:
            pieces.append((a[0] + ux * t, a[1] + uy * t, a[0] + ux * lo, a[1] + uy * lo))
        t = max(t, hi)
    if t < length - 1e-9:
        pieces.append((a[0] + ux * t, a[1] + uy * t, b[0], b[1]))
    return pieces


# --- ray casting -------------------------------------------------------------------------


def cast_walls(
    walls: FloatArray, ox: float, oy: float, dx: FloatArray, dy: FloatArray
) -> tuple[FloatArray, NDArray[np.intp]]:
    """Distance along each unit ray (dx, dy) from (ox, oy) to the first wall, and its index.

    ``inf`` (index -1) where no wall is hit.
    """
    if walls.shape[0] == 0:
        return np.full(dx.shape, np.inf), np.full(dx.shape, -1, dtype=np.intp)
    px, py = walls[:, 0] - ox, walls[:, 1] - oy
    ex, ey = walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1]
    d_x, d_y = dx[:, None], dy[:, None]
    denom = d_x * ey - d_y * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (px * ey - py * ex) / denom
        u = (px * d_y - py * d_x) / denom
    ok = (np.abs(denom) > 1e-12) & (t > 1e-9) & (u >= 0.0) & (u <= 1.0)
    t = np.where(ok, t, np.inf)
    idx = np.argmin(t, axis=1)
    best = t[np.arange(t.shape[0]), idx]
    return best, np.where(np.isfinite(best), idx, -1)


def wall_crossings(walls: FloatArray, a: ArrayLike, b: ArrayLike) -> NDArray[np.int64]:
    """Wall segments crossed by each straight segment a→b (door openings are gaps).

    ``a`` and ``b`` are points (..., 2) that broadcast against each other; the
    result has their broadcast shape without the last axis.
    """
    pa, pb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    shape = np.broadcast_shapes(pa.shape, pb.shape)[:-1]
    if walls.shape[0] == 0:
        return np.zeros(shape, dtype=np.int64)
    ax, ay = pa[..., 0, None], pa[..., 1, None]
    px, py = walls[:, 0] - ax, walls[:, 1] - ay
    ex, ey = walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1]
    dx, dy = pb[..., 0, None] - ax, pb[..., 1, None] - ay
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (px * ey - py * ex) / denom
        u = (px * dy - py * dx) / denom
    ok = (np.abs(denom) > 1e-12) & (t > 1e-9) & (t < 1.0 - 1e-9) & (u >= 0.0) & (u <= 1.0)
    out: NDArray[np.int64] = np.count_nonzero(ok, axis=-1)
    return out


def count_wall_crossings(walls: FloatArray, a: tuple[float, float], b: tuple[float, float]) -> int:
    """How many wall segments the straight segment a→b crosses (door openings are gaps)."""
    return int(wall_crossings(walls, a, b))


def _cast_boxes(
    boxes: _Boxes, ox: float, oy: float, dx: FloatArray, dy: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Entry and exit distances of each ray through each box footprint; (K, B), inf if missed."""
    rx, ry = ox - boxes.centre[:, 0], oy - boxes.centre[:, 1]
    c, s = boxes.cos, boxes.sin
    lox, loy = c * rx + s * ry, -s * rx + c * ry  # ray origin in each box's frame
    ldx = c * dx[:, None] + s * dy[:, None]
    ldy = -s * dx[:, None] + c * dy[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        ix, iy = 1.0 / ldx, 1.0 / ldy
        tx1, tx2 = (-boxes.half[:, 0] - lox) * ix, (boxes.half[:, 0] - lox) * ix
        ty1, ty2 = (-boxes.half[:, 1] - loy) * iy, (boxes.half[:, 1] - loy) * iy
    tmin = np.maximum(np.fmin(tx1, tx2), np.fmin(ty1, ty2))
    tmax = np.minimum(np.fmax(tx1, tx2), np.fmax(ty1, ty2))
    near = np.maximum(tmin, 0.0)
    hit = (tmax >= near) & np.isfinite(near)
    return np.where(hit, near, np.inf), np.where(hit, tmax, np.inf)


@dataclass
class _Trace:
    """What the rays hit: semantic ids and distances per pixel, before shading."""

    sem: NDArray[np.int32]
    t: FloatArray
    top_face: NDArray[np.bool_]
    wall_idx: NDArray[np.intp]
    walls: FloatArray
    boxes: _Boxes
    replaced: NDArray[np.bool_]
    dx: FloatArray
    dy: FloatArray


def _trace(
    scene: Scene,
    pose: PoseLike | Pose,
    extra_items: Sequence[Item],
    cam: CameraModel,
    scene_geometry: bool,
    pixels: NDArray[np.intp] | None = None,
) -> _Trace:
    """Cast the frame's pixel rays; with ``pixels``, only those (flat indices), in order."""
    if isinstance(pose, Pose):
        ox, oy, yaw = pose.x, pose.y, pose.yaw
    else:
        ox, oy, yaw = (float(v) for v in pose)
    rays = _pixel_rays(cam)
    if pixels is None:
        bin_azimuth, bin_of_pixel = rays.bin_azimuth, rays.bin_of_pixel
    else:
        # Cast only the azimuth bins the chosen pixels use.
        used, bin_of_pixel = np.unique(rays.bin_of_pixel[pixels], return_inverse=True)
        bin_azimuth = rays.bin_azimuth[used]
    prepared = CameraScene.prepare(scene)
    extras = _Boxes.build(list(extra_items))
    boxes = prepared.objects.concat(extras) if scene_geometry else extras
    walls = prepared.walls if scene_geometry else np.zeros((0, 4))
    # An extra item with a scene object's id stands in for that object (moved, or
    # measured on its own); the object's slot stays so ids remain stable.
    replaced = np.zeros(len(boxes), dtype=bool)
    if scene_geometry and len(extras):
        taken = set(extras.ids)
        replaced[: len(prepared.objects)] = [i in taken for i in prepared.objects.ids]

    az = yaw + bin_azimuth
    bdx, bdy = np.cos(az), np.sin(az)
    t_wall_bin, wall_idx = cast_walls(walls, ox, oy, bdx, bdy)
    t_wall = t_wall_bin[bin_of_pixel]
    h = cam.eye_height
    slope = rays.slope if pixels is None else rays.slope[pixels]
    with np.errstate(divide="ignore"):
        t_floor = np.where(slope < 0, -h / slope, np.inf)
        t_ceil = (
            np.where(slope > 0, (cam.wall_height - h) / slope, np.inf) if scene_geometry else np.inf
        )
    # Environment surface first: wall unless floor/ceiling is met before it.
    t_env = np.minimum(np.minimum(t_wall, t_floor), t_ceil)
    sem = np.where(
        ~np.isfinite(t_env),
        NONE_ID,
        np.where(t_env == t_wall, WALL_ID, np.where(t_env == t_floor, FLOOR_ID, NONE_ID)),
    ).astype(np.int32)
    if not scene_geometry:
        sem[:] = NONE_ID
        t_env = np.full_like(t_env, np.inf)
    t_best = t_env.copy()
    top_face = np.zeros(t_best.shape, dtype=bool)

    if len(boxes):
        near_bin, far_bin = _cast_boxes(boxes, ox, oy, bdx, bdy)
        # Cull boxes no ray reaches before a wall.
        seen = np.nonzero(np.any(near_bin < t_wall_bin[:, None], axis=0) & ~replaced)[0]
        if seen.size:
            tn = near_bin[:, seen][bin_of_pixel]
            tf = far_bin[:, seen][bin_of_pixel]
            s = slope[:, None]
            with np.errstate(divide="ignore", invalid="ignore"):
                ta = (boxes.base[seen] - h) / s
                tb = (boxes.top[seen] - h) / s
            lo = np.where(s == 0, -np.inf, np.fmin(ta, tb))
            hi = np.where(s == 0, np.inf, np.fmax(ta, tb))
            flat = s == 0
            inside_flat = (boxes.base[seen] <= h) & (h <= boxes.top[seen])
            lo = np.where(flat & ~inside_flat, np.inf, lo)
            entry = np.maximum(tn, lo)
            ok = np.isfinite(tn) & (entry <= np.minimum(tf, hi))
            t_box = np.where(ok, entry, np.inf)
            j = np.argmin(t_box, axis=1)
            tb_best = t_box[np.arange(t_box.shape[0]), j]
            win = tb_best < t_best
            t_best = np.where(win, tb_best, t_best)
            sem = np.where(win, FIRST_ITEM_ID + seen[j], sem).astype(np.int32)
            top_face = win & (lo[np.arange(lo.shape[0]), j] >= tn[np.arange(tn.shape[0]), j])
    return _Trace(
        sem,
        t_best,
        top_face,
        wall_idx[bin_of_pixel],
        walls,
        boxes,
        replaced,
        bdx[bin_of_pixel],
        bdy[bin_of_pixel],
    )


def item_pixels(
    scene: Scene,
    pose: PoseLike | Pose,
    extra_items: Sequence[Item],
    camera: CameraModel | None = None,
    *,
    scene_geometry: bool = True,
) -> int:
    """Pixels showing the last of ``extra_items`` in :func:`render`'s frame, without shading it.

    The visibility tests need only this count; items are never "outside the home",
    so the frame's outside mask, depth and colours would not change it.
    """
    cam = camera or CameraModel()
    pixels = _pixels_that_can_show(pose, extra_items[-1], cam) if extra_items else None
    if pixels is not None and pixels.size == 0:
        return 0
    trace = _trace(scene, pose, extra_items, cam, scene_geometry, pixels)
    sid = FIRST_ITEM_ID + len(trace.boxes) - 1
    return int(np.count_nonzero(trace.sem == sid))


def _pixels_that_can_show(
    pose: PoseLike | Pose, item: Item, cam: CameraModel
) -> NDArray[np.intp] | None:
    """Flat indices of the pixels whose rays could meet ``item`` (None: all of them).

    A ray meets the box only if its azimuth lies within the footprint's angular span
    and its slope within the heights the box covers over the footprint's distances,
    so tracing just these pixels counts the item exactly, at a fraction of the cost.
    """
    if isinstance(pose, Pose):
        ox, oy, yaw = pose.x, pose.y, pose.yaw
    else:
        ox, oy, yaw = (float(v) for v in pose)
    near = footprint_distance(item, ox, oy)
    if near <= 1e-6:
        return None
    c, s = math.cos(item.yaw), math.sin(item.yaw)
    hx, hy = item.size[0] / 2.0, item.size[1] / 2.0
    centre = math.atan2(item.position[1] - oy, item.position[0] - ox)
    bearings, far = [], 0.0
    for sx, sy in ((hx, hy), (hx, -hy), (-hx, hy), (-hx, -hy)):
        cx = item.position[0] + c * sx - s * sy - ox
        cy = item.position[1] + s * sx + c * sy - oy
        far = max(far, math.hypot(cx, cy))
        b = math.atan2(cy, cx) - centre
        bearings.append(math.atan2(math.sin(b), math.cos(b)))
    # The camera is outside the convex footprint, so its span is under half a turn.
    lo_az = centre + min(bearings) - yaw
    hi_az = centre + max(bearings) - yaw
    rays = _pixel_rays(cam)
    rel = rays.bin_azimuth - lo_az
    rel = np.arctan2(np.sin(rel), np.cos(rel))
    span = hi_az - lo_az
    bins_ok = (rel >= -1e-9) & (rel <= span + 1e-9)
    h = cam.eye_height
    low, top = item.base - h, item.base + item.height - h
    s_lo = low / near if low < 0 else low / far
    s_hi = top / near if top > 0 else top / far
    ok = bins_ok[rays.bin_of_pixel] & (rays.slope >= s_lo - 1e-9) & (rays.slope <= s_hi + 1e-9)
    return np.flatnonzero(ok)


def render(
    scene: Scene,
    grid: GridMap | None,
    pose: PoseLike | Pose,
    extra_items: Sequence[Item] = (),
    camera: CameraModel | None = None,
    *,
    scene_geometry: bool = True,
) -> Frame:
    """Render the egocentric frame seen from ``pose`` (x, y, yaw) with ``extra_items`` added.

    Semantic ids: 0 floor, 1 wall, 2 ceiling or nothing, then one per scene
    object (scene order) and one per extra item. An extra item whose id is a
    scene object's replaces that object.

    ``grid`` (optional) marks where the home ends: floor or ceiling seen outside
    every room (through an open front door) reads as "none". With
    ``scene_geometry=False`` only ``extra_items`` are drawn, in empty space,
    with ids from ``FIRST_ITEM_ID`` (used to measure how much of an item is hidden).
    """
    cam = camera or CameraModel()
    if isinstance(pose, Pose):
        ox, oy = pose.x, pose.y
    else:
        ox, oy = float(pose[0]), float(pose[1])
    tr = _trace(scene, pose, extra_items, cam, scene_geometry)
    sem, t_best = tr.sem, tr.t
    if grid is not None and scene_geometry:
        outside = _outside(grid, sem, ox + tr.dx * t_best, oy + tr.dy * t_best)
        sem[outside] = NONE_ID
        t_best[outside] = np.inf

    rays = _pixel_rays(cam)
    depth = (t_best / rays.horiz_norm).astype(np.float32)
    depth[~np.isfinite(depth) | (depth > cam.max_range)] = 0.0

    labels: dict[int, str] = {FLOOR_ID: "floor", WALL_ID: "wall", NONE_ID: "none"}
    categories: dict[int, str] = {FLOOR_ID: "floor", WALL_ID: "wall", NONE_ID: "none"}
    # Ids follow the scene's object order, then the extras, so they are stable per scene.
    for k, (bid, cat) in enumerate(zip(tr.boxes.ids, tr.boxes.categories, strict=True)):
        if not tr.replaced[k]:
            labels[FIRST_ITEM_ID + k] = bid
            categories[FIRST_ITEM_ID + k] = cat

    rgb = _shade(
        cam,
        sem,
        t_best,
        tr.top_face,
        tr.wall_idx,
        tr.walls,
        tr.dx,
        tr.dy,
        ox,
        oy,
        rays.slope,
        categories,
    )
    shape = (cam.height, cam.width)
    return Frame(
        rgb.reshape(shape + (3,)),
        depth.reshape(shape),
        sem.reshape(shape),
        labels,
        categories,
        cam.hfov_deg,
    )


def _outside(
    grid: GridMap, sem: NDArray[np.int32], x: FloatArray, y: FloatArray
) -> NDArray[np.bool_]:
    """Floor or ceiling pixels whose surface point lies in no room."""
    surface = (sem == FLOOR_ID) | (sem == NONE_ID)
    cols = np.floor((x - grid.origin[0]) / grid.resolution)
    rows = np.floor((y - grid.origin[1]) / grid.resolution)
    finite = np.isfinite(cols) & np.isfinite(rows)
    cols = np.where(finite, cols, -1).astype(np.int64)
    rows = np.where(finite, rows, -1).astype(np.int64)
    inb = (rows >= 0) & (cols >= 0) & (rows < grid.shape[0]) & (cols < grid.shape[1])
    room = np.full(sem.shape, -1, dtype=np.int64)
    room[inb] = grid.room_index[rows[inb], cols[inb]]
    out: NDArray[np.bool_] = surface & (room < 0) & finite
    return out


def _shade(
    cam: CameraModel,
    sem: NDArray[np.int32],
    t: FloatArray,
    top_face: NDArray[np.bool_],
    wall_idx: NDArray[np.intp],
    walls: FloatArray,
    dx: FloatArray,
    dy: FloatArray,
    ox: float,
    oy: float,
    slope: FloatArray,
    categories: dict[int, str],
) -> NDArray[np.uint8]:
    ids = max(categories) + 1
    table = np.zeros((ids, 3))
    emissive = np.zeros(ids, dtype=bool)
    for k, cat in categories.items():
        table[k] = category_colour(cat)
        emissive[k] = cat in EMISSIVE
    table[NONE_ID] = PALETTE["ceiling"]
    colour = table[sem]
    tf = np.where(np.isfinite(t), t, 0.0)
    light = 1.0 / (1.0 + 0.07 * tf)
    # Walls: brighter when faced head-on, so corners read as corners.
    is_wall = (sem == WALL_ID) & (wall_idx >= 0)
    if walls.shape[0]:
        seg = walls[np.clip(wall_idx, 0, None)]
        ex, ey = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
        facing = np.abs(dx * ey - dy * ex) / np.maximum(np.hypot(ex, ey), 1e-9)
        light = np.where(is_wall, light * (0.55 + 0.45 * facing), light)
    # Floor tiles (0.5 m) give texture and scale.
    is_floor = sem == FLOOR_ID
    fx, fy = ox + dx * tf, oy + dy * tf
    checker = (np.floor(fx / 0.5) + np.floor(fy / 0.5)) % 2
    light = np.where(is_floor, light * (0.9 + 0.1 * checker), light)
    light = np.where((sem >= FIRST_ITEM_ID) & ~top_face, light * 0.82, light)
    # Nothing at all (outside) is dark; the ceiling stays light.
    outside = ~np.isfinite(t)
    colour = np.where(outside[:, None], np.array(PALETTE["none"], dtype=float), colour)
    glow = emissive[sem]
    out = colour * light[:, None]
    if glow.any():
        # Flames: orange at the base to yellow at the tips, full brightness.
        z = np.clip(cam.eye_height + slope * tf, 0.0, None)
        frac = np.clip((z % 0.6) / 0.6, 0.0, 1.0)[:, None]
        flame = colour * (1 - frac) + _FIRE_TOP * frac
        out = np.where(glow[:, None], flame, out)
    return np.clip(out, 0, 255).astype(np.uint8)


# --- the research's "source visible" test -------------------------------------------------


@dataclass(frozen=True)
class ViewInfo:
    fraction: float  # of all image pixels that show the item
    distance: float  # metres from the robot to the nearest point of the item's footprint
    visible: bool
    occluded_fraction: float  # of the item's pixels (were nothing in the way) that are hidden


def visible_fraction(frame: Frame, item: int | str) -> float:
    """Fraction of the frame's pixels showing ``item`` (semantic id or label)."""
    sid = item if isinstance(item, int) else frame.id_of(item)
    return float(np.count_nonzero(frame.semantic == sid)) / float(frame.semantic.size)


def footprint_distance(item: Item, x: float, y: float) -> float:
    """Distance from (x, y) to the item's rotated footprint rectangle (0 inside)."""
    rx, ry = x - item.position[0], y - item.position[1]
    c, s = math.cos(item.yaw), math.sin(item.yaw)
    lx, ly = c * rx + s * ry, -s * rx + c * ry
    qx = max(abs(lx) - item.size[0] / 2.0, 0.0)
    qy = max(abs(ly) - item.size[1] / 2.0, 0.0)
    return math.hypot(qx, qy)


def coarse_model(cam: CameraModel) -> CameraModel:
    """The same camera at 6x fewer pixels, for quick rejections."""
    return replace(cam, width=64, height=48)


def item_visible(
    scene: Scene,
    pose: PoseLike | Pose,
    item: Item,
    camera: CameraModel,
    min_fraction: float = 0.01,
    max_distance: float = 5.0,
    others: Sequence[Item] = (),
    coarse: CameraModel | None = None,
) -> bool:
    """``item_in_view(...).visible`` at a fraction of the cost (no hidden fraction).

    With ``coarse``, a coarse frame decides first where it can: an item that fills
    the threshold at full size cannot fall below a quarter of it there.
    """
    x, y = (pose.x, pose.y) if isinstance(pose, Pose) else (float(pose[0]), float(pose[1]))
    if footprint_distance(item, x, y) > max_distance:
        return False
    items = [*others, item]
    if coarse is not None:
        n = item_pixels(scene, pose, items, coarse)
        if n < 0.25 * min_fraction * coarse.width * coarse.height:
            return False
    return item_pixels(scene, pose, items, camera) >= min_fraction * camera.width * camera.height


def item_in_view(
    scene: Scene,
    grid: GridMap | None,
    pose: PoseLike | Pose,
    item: Item,
    camera: CameraModel | None = None,
    min_fraction: float = 0.01,
    max_distance: float = 5.0,
    others: Sequence[Item] = (),
) -> ViewInfo:
    """The research's "source visible" test: at least ``min_fraction`` of the
    egocentric frame, within ``max_distance``, in line of sight (walls and
    furniture occlude). ``others`` are further extra items that may hide it.
    """
    if isinstance(pose, Pose):
        x, y = pose.x, pose.y
    else:
        x, y = float(pose[0]), float(pose[1])
    cam = camera or CameraModel()
    n_seen = item_pixels(scene, pose, [*others, item], cam)
    fraction = n_seen / float(cam.width * cam.height)
    n_alone = item_pixels(scene, pose, [item], cam, scene_geometry=False)
    occluded = 1.0 - min(1.0, n_seen / n_alone) if n_alone else 1.0
    distance = footprint_distance(item, x, y)
    visible = fraction >= min_fraction and distance <= max_distance
    return ViewInfo(fraction, distance, visible, occluded)

"""Sound at the robot's microphones: propagation through the home, rendered to PCM.

A deliberately simple geometric model, cheap enough to render every listen
step of every benchmark episode:

- Two candidate paths from source to robot: the straight line (losing
  ``wall_loss_db`` per wall it crosses, walls also muffling high frequencies)
  and the geodesic through the doors (the shortest free path on a walls-only
  grid, losing ``door_loss_db`` per room boundary it crosses). The louder one
  is what the robot hears: its length gives 1/r spreading, the delay, and an
  air-absorption-like low-pass that closes with distance.
- The arrival direction is where that path reaches the robot: the direct
  bearing for the straight line (same room, or through a wall), otherwise the
  point where the geodesic enters the robot's room (its door). The microphone
  array hears a plane wave from there: per-mic delays and a mild level
  difference from the robot body's shadow.
- Reverberation: a short synthetic impulse response per source-robot pair
  (exponentially decaying noise with the robot's room's RT60 from Sabine's
  formula), at a level set by the room's critical distance.
- Background noise: pink, independent per microphone, at ``noise_dbfs`` RMS.

There is no diffraction or image-source physics: this is why, as in the
research, the simulator also offers a pseudo-truth direction
(:func:`pseudo_truth_direction`). Signals are taken as their level at 1 m from
the source; output is float32 in [-1, 1] (full scale = 1), shape (frames, mics).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import weakref
import zlib
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.fft as sfft
from numpy.typing import NDArray

from sim_backend.camera import WALL_HEIGHT, CameraScene, count_wall_crossings
from sim_backend.raster import rasterize
from sim_backend.scene import Scene
from world_model.maps import GridMap

FloatArray = NDArray[np.float64]
XY = tuple[float, float]
SignalFn = Callable[[str, int, np.random.Generator], NDArray[np.float32]]

# Pre-delay of the reverberant tail after the direct sound (first reflections).
_TAIL_PREDELAY_S = 0.004
# Samples of margin around a window for the fractional-delay FFT.
_MARGIN = 64


def square_array(radius: float = 0.05, count: int = 4) -> tuple[tuple[float, float], ...]:
    """Mic positions (robot frame, x forward, y left) evenly on a circle; mic 0 faces forward."""
    return tuple(
        (radius * math.cos(2 * math.pi * k / count), radius * math.sin(2 * math.pi * k / count))
        for k in range(count)
    )


@dataclass(frozen=True)
class AcousticModel:
    """Knobs of the sound renderer (all levels in dB, lengths in metres)."""

    rate: int = 16000
    wall_loss_db: float = 20.0
    door_loss_db: float = 3.0
    # RT60 in seconds for every room; 0 derives each room's from its size (Sabine).
    rt60: float = 0.0
    absorption: float = 0.3  # mean absorption coefficient for Sabine's formula
    max_reverb_ratio_db: float = 6.0  # reverberant over direct energy, at most
    noise_dbfs: float = -55.0
    mic_positions: tuple[tuple[float, float], ...] = square_array()
    mic_directivity: float = 0.3  # level lost at the mic facing away from the sound (fraction)
    speed_of_sound: float = 343.0
    min_distance: float = 0.3
    lowpass_hz: float = 8000.0  # cutoff up to lowpass_ref_m; falls as 1/length beyond
    lowpass_ref_m: float = 4.0
    wall_cutoff_hz: float = 1500.0  # walls pass the lows and block the highs
    geodesic_resolution: float = 0.1
    max_tail_s: float = 1.0
    ir_seed: int = 0
    clip: bool = True

    def __post_init__(self) -> None:
        if not 4000 <= self.rate <= 96000:
            raise ValueError(f"rate: expected 4000–96000 Hz, got {self.rate}")
        for name in ("wall_loss_db", "door_loss_db", "max_reverb_ratio_db"):
            if not 0.0 <= getattr(self, name) <= 120.0:
                raise ValueError(f"{name}: expected 0–120 dB, got {getattr(self, name)}")
        if not 0.0 <= self.rt60 <= 5.0:
            raise ValueError(f"rt60: expected 0 (from room size) or up to 5 s, got {self.rt60}")
        if not 0.01 <= self.absorption <= 1.0:
            raise ValueError(f"absorption: expected 0.01–1, got {self.absorption}")
        if not -200.0 <= self.noise_dbfs <= 0.0:
            raise ValueError(f"noise_dbfs: expected -200–0 dBFS, got {self.noise_dbfs}")
        if not self.mic_positions or any(len(p) != 2 for p in self.mic_positions):
            raise ValueError("mic_positions: expected one or more (x, y) pairs in the robot frame")
        if any(math.hypot(*p) > 0.5 for p in self.mic_positions):
            raise ValueError("mic_positions: every mic must be within 0.5 m of the robot centre")
        if not 0.0 <= self.mic_directivity < 1.0:
            raise ValueError(
                f"mic_directivity: expected 0–1 (exclusive), got {self.mic_directivity}"
            )
        if not 250.0 <= self.speed_of_sound <= 400.0:
            raise ValueError(f"speed_of_sound: expected 250–400 m/s, got {self.speed_of_sound}")
        if not 0.05 <= self.min_distance <= 2.0:
            raise ValueError(f"min_distance: expected 0.05–2 m, got {self.min_distance}")
        for name in ("lowpass_hz", "wall_cutoff_hz"):
            if not 50.0 <= getattr(self, name) <= self.rate:
                raise ValueError(
                    f"{name}: expected 50 Hz up to the rate, got {getattr(self, name)}"
                )
        if not self.lowpass_ref_m > 0:
            raise ValueError(f"lowpass_ref_m: expected a positive length, got {self.lowpass_ref_m}")
        if not 0.02 <= self.geodesic_resolution <= 0.5:
            raise ValueError(
                f"geodesic_resolution: expected 0.02–0.5 m, got {self.geodesic_resolution}"
            )
        if not 0.05 <= self.max_tail_s <= 3.0:
            raise ValueError(f"max_tail_s: expected 0.05–3 s, got {self.max_tail_s}")

    @property
    def channels(self) -> int:
        return len(self.mic_positions)

    def render_at_robot(
        self,
        scene: Scene,
        grid: GridMap | None,
        sources: Sequence[SourceLike],
        robot_pose: tuple[float, float, float],
        window: tuple[float, float],
        rng: np.random.Generator,
        *,
        include_noise: bool = True,
    ) -> NDArray[np.float32]:
        """See :func:`render_at_robot`."""
        return render_at_robot(
            scene, grid, sources, robot_pose, window, rng, model=self, include_noise=include_noise
        )


@dataclass(frozen=True)
class Emission:
    """A sound played at ``position`` from time ``t0`` (s); ``signal`` is mono, its level at 1 m."""

    signal: NDArray[np.floating[Any]]
    position: XY
    t0: float
    gain_db: float = 0.0
    label: str = ""


SourceLike = Emission | tuple[NDArray[np.floating[Any]], XY, float]


@dataclass(frozen=True)
class Propagation:
    """How sound from one point reaches the robot."""

    gain: float  # amplitude relative to the level at 1 m
    length: float  # metres travelled
    delay_s: float
    bearing: float  # world-frame direction (rad) the sound arrives from
    via: str  # "direct" (line of sight or through walls) or "doors"
    walls: int  # walls crossed by the straight line
    doors: int  # room boundaries crossed by the geodesic
    direct_gain: float
    door_gain: float
    lowpass_hz: float
    wall_cutoff_hz: float | None  # a second low-pass when heard through a wall


# --- caches: walls-only grids per scene, distance fields per source ------------------------


class _FieldCache:
    """Distance fields per (grid, source, radius), dropped when the grid is garbage-collected."""

    def __init__(self, size: int = 64) -> None:
        self._size = size
        self._data: OrderedDict[
            tuple[int, float, float, float], tuple[weakref.ref[GridMap], Any]
        ] = OrderedDict()

    def get(self, grid: GridMap, xy: XY, radius: float) -> tuple[FloatArray, NDArray[np.int64]]:
        key = (id(grid), round(xy[0], 3), round(xy[1], 3), round(radius, 4))
        hit = self._data.get(key)
        if hit is not None and hit[0]() is grid:
            self._data.move_to_end(key)
            value: tuple[FloatArray, NDArray[np.int64]] = hit[1]
            return value
        value = grid.distance_field(xy[0], xy[1], radius)
        self._data[key] = (weakref.ref(grid), value)
        while len(self._data) > self._size:
            self._data.popitem(last=False)
        return value


_FIELDS = _FieldCache()
_SOUND_GRIDS: dict[tuple[int, float], tuple[weakref.ref[Scene], GridMap]] = {}


def sound_grid(scene: Scene, resolution: float) -> GridMap:
    """The scene's walls and doors without furniture: sound goes over a sofa, not through a wall."""
    key = (id(scene), round(resolution, 4))
    hit = _SOUND_GRIDS.get(key)
    if hit is not None and hit[0]() is scene:
        return hit[1]
    grid = rasterize(dataclasses.replace(scene, objects=()), resolution)
    _SOUND_GRIDS[key] = (weakref.ref(scene), grid)
    return grid


def _shortest_path(grid: GridMap, source: XY, target: XY, radius: float) -> list[XY] | None:
    """Grid path from ``target`` to ``source`` (target first), or None if unreachable."""
    dist, pred = _FIELDS.get(grid, source, radius)
    cell = grid.nearest_free(target[0], target[1], radius)
    if cell is None or not np.isfinite(dist[cell]):
        return None
    path = grid.path_from_field(pred, radius, cell)
    path.reverse()
    return [target, *path[1:], source] if len(path) > 1 else [target, source]


def _room_of(grid: GridMap, xy: XY) -> int:
    cell = grid.to_cell(*xy)
    return int(grid.room_index[cell]) if grid.in_bounds(cell) else -1


def _exit(grid: GridMap, path: list[XY]) -> tuple[XY | None, int]:
    """Where ``path`` (robot first) leaves the robot's room, and how many room changes it makes."""
    rooms = [_room_of(grid, p) for p in path]
    start = next((r for r in rooms if r >= 0), -1)
    exit_point: XY | None = None
    changes = 0
    current = start
    for i, r in enumerate(rooms):
        if r < 0 or r == current:
            continue
        if exit_point is None:
            a, b = path[i - 1], path[i]
            exit_point = ((a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0)
        changes += 1
        current = r
    return exit_point, changes


def geodesic_length(grid: GridMap, source_xy: XY, robot_xy: XY, radius: float) -> float:
    """Shortest-path length (m) from the robot to the source for a robot of ``radius``.

    ``inf`` when unreachable; the source's distance field is cached.
    """
    dist, _ = _FIELDS.get(grid, source_xy, radius)
    cell = grid.nearest_free(robot_xy[0], robot_xy[1], radius)
    if cell is None:
        return math.inf
    return float(dist[cell])


def pseudo_truth_direction(grid: GridMap, source_xy: XY, robot_xy: XY, radius: float) -> float:
    """The research's simulated sound direction (world frame, rad).

    The bearing from the robot to where the shortest path (for a robot of
    ``radius``) to the source leaves the robot's current room, i.e. the room
    opening the sound comes through; the direct bearing when the source is in
    the same room (or unreachable). The source's distance field is cached.
    """
    direct = math.atan2(source_xy[1] - robot_xy[1], source_xy[0] - robot_xy[0])
    path = _shortest_path(grid, source_xy, robot_xy, radius)
    if path is None:
        return direct
    point, _ = _exit(grid, path)
    if point is None:
        return direct
    return math.atan2(point[1] - robot_xy[1], point[0] - robot_xy[0])


def _room_acoustics(model: AcousticModel, scene: Scene, xy: XY) -> tuple[float, float]:
    """(RT60 s, volume m^3) of the room at ``xy``."""
    rid = scene.room_at(*xy)
    if rid is None:
        return (model.rt60 or 0.4, 40.0)
    room = scene.room(rid)
    area = room.area()
    perimeter = sum(
        math.dist(p[i], p[(i + 1) % len(p)]) for p in room.polygons for i in range(len(p))
    )
    volume = area * WALL_HEIGHT
    if model.rt60 > 0:
        return (model.rt60, volume)
    surface = 2 * area + perimeter * WALL_HEIGHT
    return (float(np.clip(0.161 * volume / (model.absorption * surface), 0.1, 2.0)), volume)


def propagate(model: AcousticModel, scene: Scene, source_xy: XY, robot_xy: XY) -> Propagation:
    """The louder of the straight-line and through-the-doors paths from source to robot."""
    walls = CameraScene.prepare(scene).walls
    d_direct = max(math.dist(source_xy, robot_xy), model.min_distance)
    n_walls = count_wall_crossings(walls, robot_xy, source_xy)
    direct_gain = (1.0 / d_direct) * 10.0 ** (-model.wall_loss_db * n_walls / 20.0)
    bearing_direct = math.atan2(source_xy[1] - robot_xy[1], source_xy[0] - robot_xy[0])

    door_gain, d_door, n_doors, bearing_door = 0.0, math.inf, 0, bearing_direct
    if n_walls:
        grid = sound_grid(scene, model.geodesic_resolution)
        path = _shortest_path(grid, source_xy, robot_xy, 0.0)
        if path is not None:
            d_door = max(
                sum(math.dist(a, b) for a, b in zip(path[:-1], path[1:], strict=True)),
                model.min_distance,
            )
            point, n_doors = _exit(grid, path)
            door_gain = (1.0 / d_door) * 10.0 ** (-model.door_loss_db * n_doors / 20.0)
            if point is not None:
                bearing_door = math.atan2(point[1] - robot_xy[1], point[0] - robot_xy[0])

    if door_gain > direct_gain:
        gain, length, bearing, via, wall_fc = door_gain, d_door, bearing_door, "doors", None
    else:
        wall_fc = model.wall_cutoff_hz if n_walls else None
        gain, length, bearing, via = direct_gain, d_direct, bearing_direct, "direct"
    lowpass = model.lowpass_hz * min(1.0, model.lowpass_ref_m / length)
    return Propagation(
        gain,
        length,
        length / model.speed_of_sound,
        bearing,
        via,
        n_walls,
        n_doors,
        direct_gain,
        door_gain,
        lowpass,
        wall_fc,
    )


# --- rendering ---------------------------------------------------------------------------


def _tail_length(model: AcousticModel, rt60: float) -> int:
    return int(_TAIL_PREDELAY_S * model.rate) + int(min(rt60, model.max_tail_s) * model.rate)


def _tail(
    model: AcousticModel, rt60: float, length: int, source_xy: XY, robot_xy: XY
) -> FloatArray:
    """Unit-energy reverberant tails, one per mic, fixed for a source-robot pair."""
    key = f"{source_xy[0]:.2f},{source_xy[1]:.2f},{robot_xy[0]:.2f},{robot_xy[1]:.2f}"
    rng = np.random.default_rng([model.ir_seed, zlib.crc32(key.encode())])
    pre = int(_TAIL_PREDELAY_S * model.rate)
    t = np.arange(length - pre) / model.rate
    env = np.exp(-6.9078 * t / rt60)  # -60 dB at t = rt60
    tails = np.zeros((model.channels, length))
    tails[:, pre:] = rng.standard_normal((model.channels, length - pre)) * env
    tails /= np.sqrt(np.sum(tails**2, axis=1, keepdims=True))
    return tails


def _pink(rng: np.random.Generator, n: int, channels: int, rate: int) -> FloatArray:
    """Pink noise: a random stretch of one long buffer (an FFT per window cost 15 ms)."""
    buf = _pink_buffer(max(n, 16 * rate), channels, rate)
    start = int(rng.integers(0, buf.shape[1] - n + 1))
    sign = np.float32(1.0 if rng.random() < 0.5 else -1.0)
    return np.asarray(buf[:, start : start + n] * sign)


@functools.lru_cache(maxsize=4)
def _pink_buffer(n: int, channels: int, rate: int) -> FloatArray:
    rng = np.random.default_rng(0x9E3779B9)
    white = rng.standard_normal((channels, n), dtype=np.float32)
    spec = sfft.rfft(white, axis=1)
    f = sfft.rfftfreq(n, 1.0 / rate).astype(np.float32)
    spec *= 1.0 / np.sqrt(np.maximum(f, np.float32(20.0)))
    pink = sfft.irfft(spec, n, axis=1)
    rms = np.sqrt(np.mean(pink**2, axis=1, keepdims=True))
    return np.asarray(pink / np.maximum(rms, 1e-12))


def _segment(x: FloatArray, start: int, length: int) -> FloatArray:
    """x[start : start + length] with zeros outside x."""
    out = np.zeros(length)
    lo, hi = max(start, 0), min(start + length, x.size)
    if hi > lo:
        out[lo - start : hi - start] = x[lo:hi]
    return out


def render_at_robot(
    scene: Scene,
    grid: GridMap | None,
    sources: Sequence[SourceLike],
    robot_pose: tuple[float, float, float],
    window: tuple[float, float],
    rng: np.random.Generator,
    *,
    model: AcousticModel | None = None,
    include_noise: bool = True,
) -> NDArray[np.float32]:
    """PCM at the robot's mics for ``window`` = (t_start, t_end) seconds: shape (frames, mics).

    Each source is an :class:`Emission` or ``(signal, (x, y), t0)``. ``grid`` is
    the robot's map; it is only checked for consistency (sound paths use a
    walls-only grid of the scene, see :func:`sound_grid`). Background noise is
    drawn from ``rng``, so the same rng state gives the same output.
    ``model`` defaults to ``AcousticModel()``.
    """
    model = model or AcousticModel()
    t_start, t_end = window
    if not (math.isfinite(t_start) and math.isfinite(t_end) and t_end > t_start):
        raise ValueError(
            f"window: expected finite (t_start, t_end) with t_end > t_start, got {window}"
        )
    rx, ry, yaw = (float(v) for v in robot_pose)
    if grid is not None and grid.room_at(rx, ry) is None and scene.room_at(rx, ry) is None:
        raise ValueError(f"robot_pose: ({rx:.2f}, {ry:.2f}) is not inside any room of the scene")
    rate = model.rate
    n_out = int(round((t_end - t_start) * rate))
    c, s = math.cos(yaw), math.sin(yaw)
    mics = np.array([(c * x - s * y, s * x + c * y) for x, y in model.mic_positions])
    mic_r = np.linalg.norm(mics, axis=1)
    mic_dir = mics / np.maximum(mic_r, 1e-9)[:, None]
    rt60, volume = _room_acoustics(model, scene, (rx, ry))
    # Beyond the critical distance the reverberant field outweighs the direct sound.
    r_crit = 0.057 * math.sqrt(volume / rt60)
    max_reverb = 10.0 ** (model.max_reverb_ratio_db / 20.0)
    # Every source shares the robot room's tail length, so all are summed in one
    # spectrum (overlap-save: the first n_tail + margin samples absorb the wrap).
    n_tail = _tail_length(model, rt60)
    n_seg = n_out + 2 * _MARGIN + n_tail
    nfft = sfft.next_fast_len(n_seg, real=True)
    # Single precision: plenty for audio, and twice as fast.
    f = sfft.rfftfreq(nfft, 1.0 / rate).astype(np.float32)
    phase = (-2j * np.pi * f / rate).astype(np.complex64)
    acc = np.zeros((model.channels, f.size), dtype=np.complex64)

    for src in sources:
        em = (
            src
            if isinstance(src, Emission)
            else Emission(np.asarray(src[0]), src[1], float(src[2]))
        )
        sig = np.asarray(em.signal, dtype=np.float64)
        if sig.ndim != 1:
            raise ValueError(f"source signal: expected mono (1-D), got shape {sig.shape}")
        if not np.all(np.isfinite(sig)):
            raise ValueError(f"source signal {em.label or em.position}: contains NaN or inf")
        prop = propagate(model, scene, em.position, (rx, ry))
        off = (em.t0 + prop.delay_s - t_start) * rate
        if off >= n_out or off + sig.size + n_tail <= 0:
            continue
        i0 = math.floor(off)
        frac = off - i0
        spec = sfft.rfft(_segment(sig, -i0 - _MARGIN - n_tail, n_seg).astype(np.float32), nfft)
        lowpass = 1.0 + (f / np.float32(prop.lowpass_hz)) ** 2
        if prop.wall_cutoff_hz is not None:
            lowpass *= 1.0 + (f / np.float32(prop.wall_cutoff_hz)) ** 2
        spec *= np.exp(phase * np.float32(frac)) / np.sqrt(lowpass)
        gain = prop.gain * 10.0 ** (em.gain_db / 20.0)
        reverb = gain * min(prop.length / r_crit, max_reverb)
        u = np.array([math.cos(prop.bearing), math.sin(prop.bearing)])
        # Mics nearer the arriving wave front hear it earlier (plane wave).
        lead = ((mics @ u) / model.speed_of_sound * rate).astype(np.float32)
        shadow = 1.0 - model.mic_directivity * (1.0 - (mic_dir @ u) * (mic_r > 0)) / 2.0
        steer = np.exp(-phase[None, :] * lead[:, None])
        steer *= (gain * shadow).astype(np.float32)[:, None]
        tail = _tail(model, rt60, n_tail, em.position, (rx, ry)).astype(np.float32)
        steer += np.float32(reverb) * sfft.rfft(tail, nfft, axis=1)
        acc += spec[None, :] * steer

    y = sfft.irfft(acc, nfft, axis=1)
    out = np.array(y[:, _MARGIN + n_tail : _MARGIN + n_tail + n_out], dtype=np.float64)
    if include_noise and model.noise_dbfs > -200.0:
        out += _pink(rng, n_out, model.channels, rate) * 10.0 ** (model.noise_dbfs / 20.0)
    if model.clip:
        np.clip(out, -1.0, 1.0, out=out)
    return np.ascontiguousarray(out.T, dtype=np.float32)


# --- distractors -------------------------------------------------------------------------

DISTRACTOR_KINDS: tuple[str, ...] = ("door_slam", "dishes", "tv", "speech", "footsteps")


def random_point_in_room(
    scene: Scene, room_id: str, rng: np.random.Generator, margin: float = 0.3
) -> XY:
    """A uniformly random point in a room, about ``margin`` inside its bounding box."""
    room = scene.room(room_id)
    xs = [p[0] for poly in room.polygons for p in poly]
    ys = [p[1] for poly in room.polygons for p in poly]
    for _ in range(200):
        x = float(rng.uniform(min(xs) + margin, max(xs) - margin))
        y = float(rng.uniform(min(ys) + margin, max(ys) - margin))
        if room.contains(x, y):
            return (x, y)
    return room.centroid()


def schedule_distractors(
    scene: Scene,
    duration_s: float,
    rng: np.random.Generator,
    kinds: Sequence[str] = DISTRACTOR_KINDS,
    per_minute: float = 2.0,
    level_db: tuple[float, float] = (-12.0, 0.0),
    rate: int = 16000,
    signal_fn: SignalFn | None = None,
) -> list[Emission]:
    """Everyday sounds at random times and places over an episode, to mix with the event.

    Draw once per episode and pass the result to every :func:`render_at_robot`
    call with the event, so overlapping windows hear the same distractors.
    ``signal_fn(kind, rate, rng)`` makes each signal; by default
    :func:`sim_backend.sound_sources.render_source`.
    """
    if duration_s <= 0 or per_minute < 0:
        raise ValueError("duration_s must be positive and per_minute not negative")
    if not kinds:
        return []
    if signal_fn is None:
        try:
            from sim_backend.sound_sources import render_source
        except ImportError as exc:  # pragma: no cover - the module ships with the package
            raise RuntimeError(
                "schedule_distractors needs sim_backend.sound_sources or a signal_fn"
            ) from exc

        def signal_fn(kind: str, r: int, g: np.random.Generator) -> NDArray[np.float32]:
            return render_source(kind, r, g)

    count = int(rng.poisson(per_minute * duration_s / 60.0))
    out = []
    for _ in range(count):
        kind = str(kinds[int(rng.integers(len(kinds)))])
        room = scene.rooms[int(rng.integers(len(scene.rooms)))].id
        pos = random_point_in_room(scene, room, rng)
        t0 = float(rng.uniform(0.0, duration_s))
        gain = float(rng.uniform(*level_db))
        out.append(Emission(signal_fn(kind, rate, rng), pos, t0, gain, kind))
    out.sort(key=lambda e: e.t0)
    return out
